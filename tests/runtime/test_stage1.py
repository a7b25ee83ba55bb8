"""Stage 1 runs: deterministic, resumable after a kill, and careful with bad run directories."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hdsl.cli import main
from hdsl.runtime.stage1 import smoothed, wilson

TINY = ["--set", "ga.population=6", "--set", "ga.generations=3", "--set", "ga.episodes=6",
        "--set", "stage1.library=3", "--set", "stage1.reeval_episodes=6", "--set", "stage1.table_episodes=8",
        "--set", "stage1.reds=[1,2]", "--set", "stage1.blues=[1,2]", "--cells", "1-2x1-2", "-q"]


def _run(out: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hdsl", "evolve", "--out", str(out), *TINY, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _results(out: Path) -> dict:
    res = {}
    for f in sorted((out / "stage1").glob("cell_*/result.json")):
        d = json.loads(f.read_text())
        res[f.parent.name] = (d["best"], d["library"], d["curve"], d["random"], d["final"])
    return {"cells": res, "ptable": json.loads((out / "stage1" / "ptable.json").read_text())}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("s1") / "run"
    p = _run(out)
    _, err = p.communicate(timeout=900)
    assert p.returncode == 0, err
    return out


def test_wilson_interval_contains_the_rate():
    lo, hi = wilson(30, 100)
    assert lo < 0.3 < hi and 0.2 < lo and hi < 0.41
    assert wilson(0, 0) == (0.0, 1.0)
    assert np.all(smoothed([0, 10], [10, 10]) > 0) and np.all(smoothed([0, 10], [10, 10]) < 1)


def test_stage1_writes_the_table_and_libraries(uninterrupted):
    table = json.loads((uninterrupted / "stage1" / "ptable.json").read_text())
    assert np.array(table["p"]).shape == (2, 2)
    assert all(0 < x < 1 for row in table["p"] for x in row)
    assert np.array(table["episodes"]).min() == 8
    for cell in ("cell_r1b1", "cell_r2b2"):
        assert (uninterrupted / "stage1" / cell / "library.npz").exists()
    assert (uninterrupted / "stage1" / "heatmaps.png").exists()


def test_killed_run_resumes_to_the_same_result(uninterrupted, tmp_path):
    out = tmp_path / "killed"
    p = _run(out)
    deadline = time.time() + 600
    # wait for the first checkpoint of the second cell, then kill without warning
    while time.time() < deadline and not list((out / "stage1").glob("cell_r1b2/checkpoint.npz")):
        time.sleep(0.2)
        if p.poll() is not None:
            break
    if p.poll() is None:
        os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    p2 = _run(out)
    _, err = p2.communicate(timeout=900)
    assert p2.returncode == 0, err
    assert _results(out) == _results(uninterrupted)


def test_a_foreign_run_directory_is_refused(uninterrupted, capsys):
    before = (uninterrupted / "stage1" / "ptable.json").read_text()
    argv = ["evolve", "--out", str(uninterrupted), *TINY[:-1]]
    argv[argv.index("ga.generations=3")] = "ga.generations=4"
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "different stage1 config" in err and "Traceback" not in err
    assert (uninterrupted / "stage1" / "ptable.json").read_text() == before


def test_a_corrupt_checkpoint_is_reported_not_deleted(tmp_path, capsys):
    out = tmp_path / "corrupt"
    cell = out / "stage1" / "cell_r1b1"
    # a finished run; then its cell is made to look interrupted, with garbage for a checkpoint
    argv = ["evolve", "--out", str(out), *TINY]
    p = subprocess.run([sys.executable, "-m", "hdsl", *argv, "--set", "ga.generations=1", "--cells", "1x1"], capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr
    # A truncated library of a finished cell is finished again from the GA checkpoint, with a warning: the same bytes.
    lib = cell / "library.npz"
    good = lib.read_bytes()
    lib.write_bytes(good[: len(good) // 2])
    assert main(["evolve", "--out", str(out), *TINY, "--set", "ga.generations=1", "--cells", "1x1"]) == 0
    err = capsys.readouterr().err
    assert f"warning: {lib}: this cell's library is corrupt (" in err and "recomputing it from the cell's GA checkpoint" in err
    assert lib.read_bytes() == good
    ck = cell / "checkpoint.npz"
    (cell / "result.json").unlink()
    ck.write_bytes(b"this is not a checkpoint")
    assert main(["evolve", "--out", str(out), *TINY, "--set", "ga.generations=1", "--cells", "1x1"]) == 2
    err = capsys.readouterr().err
    assert "corrupt GA checkpoint" in err and "restart that cell's GA" in err and "Traceback" not in err
    assert ck.read_bytes() == b"this is not a checkpoint"


def test_bad_cli_input_exits_2(capsys, tmp_path):
    assert main(["evolve", "--out", str(tmp_path / "x"), "--set", "ga.population=-4"]) == 2
    assert "ga.population" in capsys.readouterr().err
    assert main(["evolve", "--out", str(tmp_path / "x"), "--cells", "9x9"]) == 2
    assert main(["evolve", "--out", str(tmp_path / "x"), "--cells", "banana"]) == 2
    assert main(["evolve", "--out", str(tmp_path / "x"), "--set", "nonsense"]) == 2


def test_shape_plans_cover_every_cell_and_follow_the_budget():
    from hdsl.runtime.runconfig import load_run_config
    from hdsl.runtime.stage1 import cell_episodes, cells, plan_shapes, shape_units

    grid = cells(load_run_config("paper"))
    assert plan_shapes(grid, 10, "padded") == {c: (5, 8) for c in grid}
    assert plan_shapes(grid, 10, "exact") == {c: c for c in grid}
    # a small budget is not worth a second compilation; the paper's is worth one per cell
    assert set(plan_shapes(grid, cell_episodes(load_run_config("quick"))).values()) == {(5, 8)}
    assert plan_shapes(grid, cell_episodes(load_run_config("paper"))) == {c: c for c in grid}
    for n in (3_000, 30_000, 300_000):
        plan = plan_shapes(grid, n)
        assert plan == plan_shapes(list(reversed(grid)), n)  # the plan depends on the cells, not their order
        assert all(R >= r and B >= b for (r, b), (R, B) in plan.items())
        # each cell at the cheapest chosen shape that holds it
        chosen = set(plan.values())
        assert all(shape_units(*plan[c]) == min(shape_units(*s) for s in chosen if s[0] >= c[0] and s[1] >= c[1])
                   for c in grid)
    sizes = [len(set(plan_shapes(grid, n).values())) for n in (1_000, 300_000, 3_000_000, 30_000_000)]
    assert sizes == sorted(sizes) and sizes[0] == 1 and sizes[-1] == len(grid)
    with pytest.raises(ValueError, match="shape policy"):
        plan_shapes(grid, 10, "bucketed")


def test_padding_a_cell_changes_no_outcome():
    """Absent agents (padding) leave every outcome of the real ones as it is, bit for
    bit, with the shipped library (whose programs read squad sizes and slots) and
    attacker; so Stage 1's shape plan cannot change a result. (blues_lost counts
    the absent blues, so it is compared on the real team.)"""
    import jax

    from hdsl.cli._run_common import load_tables
    from hdsl.runtime import ga
    from hdsl.runtime.runconfig import load_run_config
    from hdsl.runtime.sim import Tables, episode_keys, evaluate_items
    from hdsl.runtime.stage1 import Evaluator, ga_params

    cfg = load_run_config("quick")
    blue, red = load_tables(cfg)
    tables = Tables(blue, red)
    P, E = 16, 24
    for r, b in ((1, 1), (2, 3)):
        params = ga_params(cfg, r, b, blue, len(cfg.sim.warehouses))
        pop = ga.init(jax.random.key(10 * r + b), ga.GAParams(**{**params.__dict__, "population": P})).population
        keys = episode_keys(jax.random.key(5), E)
        items = np.repeat(np.arange(P, dtype=np.int32), E), np.tile(np.arange(E), P)
        got = {}
        for team in (None, (3, 4)):
            chroms = Evaluator(tables, cfg.sim, pop=P, items=P * E, slots=P * E, team=team).pad_team(pop)
            got[team] = evaluate_items(keys[items[1]], items[0], chroms, tables, cfg.sim, slots=P * E)
        exact, padded = got[None], got[(3, 4)]
        assert 0 < int(np.asarray(exact.win).sum()) < P * E  # a contest, not a trivial cell
        for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):  # absent blues are not counted lost
            np.testing.assert_array_equal(np.asarray(getattr(padded, field)), np.asarray(getattr(exact, field)),
                                          err_msg=f"{r}x{b}: {field}")
