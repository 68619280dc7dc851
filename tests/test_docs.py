"""Every ```python block of README.md and docs/*.md runs as written.

Each block runs on its own, in a fresh scratch folder (the current directory) that holds a
small stand-in for a trained store at ``runs/hopper-ipd/population`` (random policies: the
snippets must not depend on how good the members are). A block preceded by the line
``<!-- no-test -->`` is skipped; blocks that train a population are marked slow.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from ipd_zoo import Population

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
SKIP_MARK = "<!-- no-test -->"
STORE = Path("runs/hopper-ipd/population")


def _blocks() -> list:
    found = []
    for doc in DOCS:
        text = doc.read_text()
        for match in BLOCK.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            before = text[: match.start()].rstrip().splitlines()
            skipped = bool(before) and before[-1].strip() == SKIP_MARK
            code = match.group(1)
            marks = [pytest.mark.slow] if "train_population(" in code else []
            if skipped:
                marks.append(pytest.mark.skip(reason=f"marked {SKIP_MARK}"))
            name = f"{doc.relative_to(ROOT)}:{line}"
            found.append(pytest.param(name, code, marks=marks, id=name))
    return found


@pytest.fixture(scope="module")
def stand_in_store(tmp_path_factory, make_mlp) -> Path:
    """Three random Hopper members, recorded as a training run would record them."""
    path = tmp_path_factory.mktemp("docs") / STORE
    store = Population(path, task="Hopper-v5", create=True)
    for i in range(3):
        store.freeze(make_mlp(10 + i, 11, 3, hidden=(16,)),
                     metadata={"method": "ipd", "threshold": 0.6, "seed": i, "final_return": 0.0})
    return path


def test_the_docs_have_snippets():
    names = [p.values[0] for p in _blocks()]
    assert any(n.startswith("README.md") for n in names)
    for page in ("mechanics", "python-api", "adding-a-task"):
        assert any(n.startswith(f"docs/{page}.md") for n in names), page


@pytest.mark.parametrize("name, code", _blocks())
def test_snippet_runs(name, code, stand_in_store, tmp_path, monkeypatch, capsys):
    shutil.copytree(stand_in_store, tmp_path / STORE)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, name, "exec"), {"__name__": "__docs__"})
    assert capsys.readouterr().out.strip(), f"{name} printed nothing: a snippet should show its result"
