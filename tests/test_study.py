"""The robustness study on a real dask LocalCluster: cases stored, resumed, table and plots."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("distributed")

from falconlfd.cli import main
from falconlfd.errors import InputError
from falconlfd.study import StudyGrid, cases_of, run_study

ARGS = ["--toys", "40", "--mismatch", "1.2", "--noise", "0.5", "--seeds", "1", "--plants", "sim",
        "--identify-duration", "8", "--workers", "1"]


def test_study_runs_stores_resumes_and_reports(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "robustness", "--out", str(out), *ARGS]) == 0
    text = capsys.readouterr().out
    assert "Robustness study" in text and "2/2" in text
    files = sorted((out / "cases").glob("*.json"))
    assert len(files) == 2 and len(list((out / "identified").glob("*.json"))) == 1
    table = (out / "table.md").read_text()
    assert "| sim | identified |" in table and "| sim | Table 1 |" in table
    assert "adaptive RMS <= 0.5 mm" in table and "computed torque, same model" in table
    assert (out / "robustness_noise.png").stat().st_size > 1000
    res = {json.loads(f.read_text())["case"]["identified"]: json.loads(f.read_text()) for f in files}
    # the plant is 20 % heavier than Table 1: the identified model sees no phantom toy, Table 1 does
    assert abs(res[True]["controllers"]["adaptive"]["unloaded_g"]) < 5.0
    assert res[False]["controllers"]["adaptive"]["unloaded_g"] > 10.0
    # resume: nothing is recomputed; a lost case is recomputed alone
    before = {f.name: f.stat().st_mtime_ns for f in files}
    grid = StudyGrid(toys=(40.0,), mismatch=(1.2,), noise=(0.5,), seeds=(0,), plants=("sim",),
                     identify_duration=8.0)
    seen = []
    run_study(grid, out, workers=1, plots=False, progress=lambda d, n: seen.append((d, n)))
    assert seen == [(2, 2)]
    assert {f.name: f.stat().st_mtime_ns for f in files} == before
    lost = next(c for c in cases_of(grid) if not c.identified)
    (out / "cases" / f"{lost.key}.json").unlink()
    seen.clear()
    run_study(grid, out, workers=1, plots=False, progress=lambda d, n: seen.append((d, n)))
    assert seen == [(1, 2), (2, 2)]
    assert (out / "cases" / f"{lost.key}.json").exists()


def test_study_grid_is_checked():
    with pytest.raises(InputError, match="plants"):
        StudyGrid(plants=("lego",))
    with pytest.raises(InputError, match="mismatch"):
        StudyGrid(mismatch=(3.0,))
