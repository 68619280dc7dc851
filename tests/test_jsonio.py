"""The one JSON helper: numpy and tuples as plain JSON, non-finite floats as null, bad values named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ipd_zoo.fileio.jsonio import dumps, to_jsonable


def test_numpy_tuples_paths_and_non_finite_floats():
    value = {"a": np.int64(3), "b": np.float32(0.5), "c": (1, 2), "d": np.arange(3), "e": float("nan"),
             "f": [np.inf, 1.5], "g": Path("x/y"), "h": None, "i": True}
    assert to_jsonable(value) == {"a": 3, "b": 0.5, "c": [1, 2], "d": [0, 1, 2], "e": None, "f": [None, 1.5],
                                  "g": "x/y", "h": None, "i": True}
    text = dumps(value)
    assert text.endswith(b"\n") and json.loads(text)["d"] == [0, 1, 2]


def test_bad_values_are_named_by_where_they_are():
    with pytest.raises(TypeError, match=r"settings\['x'\]\[1\] is a set"):
        to_jsonable({"x": [1, {2}]}, "settings")
    with pytest.raises(TypeError, match="non-string key 3"):
        dumps({3: "a"})
