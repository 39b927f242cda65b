"""The docs' result tables are generated from the committed result files (benchmarks/results/), not
typed by hand: editing a table, or committing a result without regenerating, fails here."""

from __future__ import annotations

import json

import pytest

from benchmarks import report
from benchmarks._common import RESULTS
from uhi_sim.bench.results import read_result, write_result


def test_docs_equal_what_the_result_files_generate():
    docs = report.documents()
    assert {p.name for p in docs} == {"performance.md", "accuracy.md"}
    for path, (text, generated) in docs.items():
        assert text == generated, f"{path} is not what `python -m benchmarks.report` writes from {RESULTS}"


def test_every_committed_result_says_what_ran_where_and_when():
    names = set()
    for path in RESULTS.glob("*.json"):
        doc = read_result(path)
        assert path.stem == doc["benchmark"] and doc["benchmark"] in report.TABLES
        assert doc["commit"] != "unknown" and doc["date"].endswith("Z")
        assert doc["machine"]["cpu"] and doc["machine"]["cores"] >= 1 and doc["machine"]["python"]
        names.add(doc["benchmark"])
    assert {"throughput", "buffers", "frame", "workers", "accuracy", "sky_directions"} <= names


def test_render_rewrites_only_between_the_markers():
    text = ("# Performance\n\nprose before\n\n<!-- BEGIN results:frame -->\nold table\n<!-- END results:frame -->\n\n"
            "prose after\n<!-- BEGIN results:gone -->\nkept\n<!-- END results:gone -->\n")
    out = report.render(text, {"frame": "| new |", "workers": "| added |"})
    assert out.startswith("# Performance\n\nprose before\n\n<!-- BEGIN results:frame -->\n| new |\n"
                          "<!-- END results:frame -->\n\nprose after\n")
    assert "<!-- BEGIN results:gone -->\nkept\n<!-- END results:gone -->" in out  # no result: left alone
    assert out.endswith("<!-- BEGIN results:workers -->\n| added |\n<!-- END results:workers -->\n")
    assert report.render(out, {"frame": "| new |", "workers": "| added |"}) == out  # regenerating changes nothing
    assert report.render("", {"frame": "x"}, "Performance").startswith("# Performance\n\n<!-- BEGIN results:frame -->")


def test_a_hand_edited_table_is_caught(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    for path, (_, generated) in report.documents().items():
        (docs / path.name).write_text(generated, encoding="utf-8")
    assert all(a == b for a, b in report.documents(docs).values())
    perf = docs / "performance.md"
    text = perf.read_text(encoding="utf-8")
    perf.write_text(text.replace("<!-- END results:frame -->", "| a number typed by hand |\n<!-- END results:frame -->"),
                    encoding="utf-8")
    assert not all(a == b for a, b in report.documents(docs).values())
    perf.write_text(text.replace("# Performance", "# Performance, and prose around the tables"), encoding="utf-8")
    assert all(a == b for a, b in report.documents(docs).values())  # the prose is the docs' own


def test_result_file_round_trip_and_collect(tmp_path):
    import numpy as np

    out = tmp_path / "outputs" / "frame"
    doc = write_result(out / "frame.json", "frame", {"suns": np.int64(2), "path": tmp_path},
                       {"ms": np.array([1.5, 2.0]), "nan": float("nan")}, gl_renderer="test renderer",
                       code=tmp_path, command="python -m benchmarks.frame --quick")
    assert doc["commit"] == "unknown" and doc["dirty"] is None  # tmp_path is not a git checkout
    assert doc["parameters"] == {"suns": 2, "path": str(tmp_path)} and doc["results"]["ms"] == [1.5, 2.0]
    assert read_result(out / "frame.json")["machine"]["gl_renderer"] == "test renderer"
    (out / "other.json").write_text(json.dumps({"not": "a result"}))
    results = tmp_path / "results"
    results.mkdir()
    assert report.collect(tmp_path / "outputs", results) == [results / "frame.json"]
    with pytest.raises(ValueError, match="not a benchmark result file"):
        read_result(out / "other.json")
