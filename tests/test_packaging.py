"""The package's metadata: authors and classifiers in pyproject, a CITATION.cff with the papers."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_names_its_authors_and_classifiers():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["authors"] == [{"name": "The ipd-zoo developers"}]
    assert "Typing :: Typed" in project["classifiers"]  # both packages ship py.typed
    assert "urls" not in project  # no repository address exists yet: none is invented


def test_citation_cites_the_project_and_the_papers():
    yaml = pytest.importorskip("yaml")
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["authors"] == [{"name": "The ipd-zoo developers"}]
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert citation["version"] == project["version"]
    titles = {r["title"]: r for r in citation["references"]}
    ipd = titles["Novel Policy Seeking with Constrained Optimization"]
    assert [a["family-names"] for a in ipd["authors"]] == ["Sun", "Peng", "Dai", "Lin", "Zhou"]
    assert "Interior Policy Differentiation" in ipd["notes"] and "2005.10696" in ipd["url"]
    baselines = titles["Learning Novel Policies For Tasks"]
    assert [a["family-names"] for a in baselines["authors"]] == ["Zhang", "Yu", "Turk"]
    assert baselines["year"] == 2019 and "ICML" in baselines["conference"]["name"]
