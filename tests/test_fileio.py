"""JSON text and atomic writes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from amtlog.io.fileio import atomic_write_text, json_text

leaf = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text()
)
docs = st.recursive(
    leaf, lambda kids: st.lists(kids) | st.dictionaries(st.text(), kids), max_leaves=30
)


@given(docs)
def test_json_text_is_the_same_document(doc: object) -> None:
    assert json.loads(json_text(doc)) == doc


def test_flat_objects_one_per_line_nested_ones_indented() -> None:
    doc = {"recordings": [{"path": "a", "startups": [{"i": 0, "ci": [1.0, 2.0]}, {"i": 1}]}]}
    lines = json_text(doc).splitlines()
    assert '        {"i": 0, "ci": [1.0, 2.0]},' in lines
    assert '        {"i": 1}' in lines
    assert '      "path": "a",' in lines
    assert json_text({"x": np.float64(1.5)}) == '{\n  "x": 1.5\n}\n'


def test_json_text_refuses_nan() -> None:
    with pytest.raises(ValueError, match="not JSON compliant"):
        json_text({"x": [{"y": math.nan}]})


def test_atomic_write_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "out" / "a.json"
    atomic_write_text(target, json_text({"a": 1}))
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in target.parent.iterdir()] == ["a.json"]
