"""The generated documents (docs/accuracy_and_cost.md, docs/api.md) are what docs/generate.py
writes from the committed snapshot and docstrings: never hand-edited out of step."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def generate():
    spec = importlib.util.spec_from_file_location("docs_generate", ROOT / "docs" / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_documents_are_up_to_date(generate):
    for path, text in generate.documents().items():
        assert path.read_text() == text, f"{path.name} is out of date: run `make docs`"
    assert generate.main(["--check"]) == 0


def test_accuracy_tables_hold_every_record_of_the_snapshot(generate):
    snap = json.loads(generate.SNAPSHOT.read_text())
    assert {"commit", "date", "mode"} <= set(snap["provenance"])
    text = generate.ACCURACY.read_text()
    r = snap["results"]
    for record in r["checks"] + r["findings"] + r["stability_matrix"]:
        assert f"| {record['name']} |" in text
    assert f"{sum(c['passed'] for c in r['checks'])} of {len(r['checks'])} checks pass" in text


def test_api_lists_every_public_name(generate):
    import stickslip

    text = generate.API.read_text()
    for name in stickslip.__all__:
        assert f"\n## {name}\n" in text


def test_snapshot_refresh_keeps_the_tables_data_and_records_its_origin(
    generate, tmp_path, monkeypatch
):
    report = tmp_path / "report"
    report.mkdir()
    results = {"quick": False, "checks": [{"name": "c", "passed": True, "details": [1, 2]}]}
    (report / "results.json").write_text(json.dumps(results))
    monkeypatch.setattr(generate, "SNAPSHOT", tmp_path / "data" / "snap.json")
    generate.refresh_snapshot(report)
    snap = json.loads(generate.SNAPSHOT.read_text())
    assert snap["results"] == {"quick": False, "checks": [{"name": "c", "passed": True}]}
    assert snap["provenance"]["mode"] == "full" and snap["provenance"]["commit"]
    assert snap["benchmarks"] == {}
    # a benchmark report beside it is taken whole; a later refresh without one keeps it
    (report / "bench_monte_carlo.json").write_text(json.dumps({"quick": True, "speed": []}))
    generate.refresh_snapshot(report)
    bench = json.loads(generate.SNAPSHOT.read_text())["benchmarks"]["bench_monte_carlo"]
    assert bench["report"] == {"quick": True, "speed": []}
    assert bench["provenance"]["mode"] == "quick"
    (report / "bench_monte_carlo.json").unlink()
    generate.refresh_snapshot(report)
    assert json.loads(generate.SNAPSHOT.read_text())["benchmarks"]["bench_monte_carlo"] == bench
    with pytest.raises(SystemExit, match="no results.json"):
        generate.refresh_snapshot(tmp_path / "missing")


def test_the_readme_python_example_runs():
    """The README's "Python API" block, run as written (a Monte Carlo of 1e4 s at two drives, a
    default Fokker-Planck solve and evolve until stationary on the full model: ~1 min, ~1 GB):
    every name and call a new user copies from it exists and works. In the fast set, not
    `slow`: the block is the first code a user runs, and it broke once unnoticed."""
    import warnings

    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Python API", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    with warnings.catch_warnings():
        # a ResolutionWarning of a grid is information for the reader, not a broken example
        warnings.simplefilter("ignore")
        exec(compile(block, "README.md (Python API)", "exec"), namespace)
    sol, res = namespace["sol"], namespace["res"]
    assert 0.0 < sol.stuck_fraction < 1.0
    edges, density = namespace["edges"], namespace["density"]
    # unit mass but for the x range's cut 6 sigma beyond the u range, where nothing lies
    assert abs(float((density * (edges[1:] - edges[:-1])).sum()) - 1.0) < 1e-9
    # evolve until stationary ends on the stationary solution of the same drive: the issue's
    # 1e-4 (measured 2.5e-8 at its 1e-9 stationarity stop)
    assert abs(res.final.stuck_fraction - sol.stuck_fraction) < 1e-4
