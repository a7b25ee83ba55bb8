"""hdslc run end to end on a tiny grid: the report exists, and a killed run resumes to the same result.

The uninterrupted run uses one CPU device and the killed one two, so the
comparison also checks that the results do not depend on the device count."""

import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

TINY = ["--set", "ga.population=6", "--set", "ga.generations=2", "--set", "ga.episodes=6",
        "--set", "stage1.library=3", "--set", "stage1.reeval_episodes=6", "--set", "stage1.table_episodes=8",
        "--set", "stage1.reds=[1,2]", "--set", "stage1.blues=[1,2]",
        "--set", "pipeline.reds=[3]", "--set", "pipeline.ratios=[1.0]", "--set", "pipeline.k=2",
        "--set", "pipeline.allocations=2", "--set", "pipeline.population=6", "--set", "pipeline.episodes=6",
        "--set", "pipeline.rounds=2", "--set", "pipeline.heldout_episodes=16", "--set", "pipeline.baseline_population=6",
        "--set", "difficulty.reds=[2,3]", "--set", "difficulty.ratios=[1.0]", "--set", "difficulty.population=3",
        "--set", "difficulty.episodes=4", "-q"]


def _run(out, cpu_devices):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS")}
    return subprocess.Popen([sys.executable, "-m", "hdsl", "run", "--out", str(out), *TINY],
                            env=dict(env, HDSL_CPU_DEVICES=str(cpu_devices)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "r"
    p = _run(out, 1)
    _, err = p.communicate(timeout=1500)
    assert p.returncode == 0, err
    return out


def test_the_report_holds_every_figure(full_run):
    page = (full_run / "index.html").read_text()
    for name in ("fig5_heatmaps", "fig6_cooccurrence", "learning_curve", "stage1/heatmaps", "stage1/learning_curves",
                 "best_R3_B3_launch", "difficulty/curve.png"):
        assert name in page
    assert "Difficulty curve of this run&#x27;s scenario (paper-fit)" in page
    curve = json.loads((full_run / "difficulty" / "curve.json").read_text())
    assert {(r["reds"], r["blues"]) for r in curve["rows"]} == {(2, 2), (3, 3)}
    assert page.count("<img") == page.count("<figcaption>") >= 6  # every figure has its caption
    captions = re.findall(r"<figcaption>(.*?)</figcaption>", page, re.S)
    assert len(set(captions)) == len(captions)  # its own: the launch, a later frame and the animation too
    assert "<details>" in page and "<ol" not in page  # the full comparisons folded; heuristics numbered once (#0)
    assert "np.float" not in page and "Paired comparisons" in page and "paper" in page
    summary = json.loads((full_run / "summary.json").read_text())
    rows = summary["rows"]
    assert {r["method"] for r in rows} == {"random", "GA baseline", "GA, matched budget", "Stage 3", "Stage 4"}
    for r in rows:
        assert 0 <= r["top10_ci95"][0] <= r["top10"] <= r["top10_ci95"][1] <= 1
        assert r["episodes"] == 16 and r["budget_episodes"] > 0
    comp = summary["comparisons"]["R3_B3"]["stage4-stage3"]
    for stat in ("best", "top10"):
        lo, hi = comp[stat]["ci95"]
        assert lo <= comp[stat]["diff"] <= hi and comp[stat]["verdict"] in (">", "<", "≈")
    assert len(summary["paper"]) == 8


def test_the_report_renders_in_a_real_browser(full_run, tmp_path, ci_tool):
    """index.html in headless Chromium: the page and its figures load, plain numbers, a caption under every figure."""
    import shutil

    import matplotlib.image

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    ci_tool("chromium", chromium is not None, "apt-get install chromium")
    page = (full_run / "index.html").as_uri()
    flags = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--window-size=1280,3000"]
    dom = subprocess.run([*flags, "--dump-dom", page], capture_output=True, text=True, timeout=180).stdout
    assert "<h1>hdsl run report</h1>" in dom and "np.float" not in dom
    assert dom.count("<figcaption>") == dom.count("<img") >= 6
    shot = tmp_path / "page.png"
    subprocess.run([*flags, f"--screenshot={shot}", page], capture_output=True, timeout=180)
    pixels = matplotlib.image.imread(shot)
    assert pixels.shape[:2] == (3000, 1280)
    dark = (pixels[..., :3].mean(axis=2) < 0.5).mean()
    assert dark > 0.01  # text and figures were drawn, not a blank page


@pytest.mark.parametrize("setting, named", [
    ("pipeline.reds=[0]", "pipeline.reds"),
    ("pipeline.ratios=[0.1]", "B/R = 0.1"),
    ("pipeline.ratios=[]", "pipeline.ratios"),
    ("pipeline.attribution=bogus", "pipeline.attribution"),
    ("pipeline.refinement=sometimes", "pipeline.refinement"),
    ("pipeline.ratios=[9.0]", "B = 27"),
])
def test_bad_pipeline_settings_stop_before_stage1(tmp_path, capsys, setting, named):
    from hdsl.cli import main

    out = tmp_path / "never"
    code = main(["run", "--out", str(out), *TINY[:-1], "--set", setting])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err
    assert not out.exists()


def test_a_killed_pipeline_resumes_to_the_same_result(full_run, tmp_path):
    out = tmp_path / "k"
    p = _run(out, 2)
    deadline = time.time() + 1200
    while time.time() < deadline and p.poll() is None and not list(out.glob("pipeline/*/rounds.npz")):
        time.sleep(0.2)
    if p.poll() is None:
        os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=60)
    p2 = _run(out, 2)
    _, err = p2.communicate(timeout=1500)
    assert p2.returncode == 0, err
    a = json.loads((full_run / "summary.json").read_text())["rows"]
    b = json.loads((out / "summary.json").read_text())["rows"]
    assert a == b


def test_paper_ga_stops_after_a_generation_measures_it_and_resumes_to_the_uninterrupted_result(full_run, tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("paper_ga", Path(__file__).resolve().parents[2] / "bench" / "paper_ga.py")
    paper_ga = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(paper_ga)
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        shutil.copytree(full_run, d)
    small = ["--scenarios", "3x1.0", "--population", "6", "--generations", "3", "--episodes", "4", "--json"]
    assert paper_ga.main(["--run", str(a), *small, "--stop-after", "0"]) == 2
    assert "--stop-after: expected a generation from 1 to 3, got 0" in capsys.readouterr().err
    assert paper_ga.main(["--run", str(a), *small, "--stop-after", "2"]) == 0
    folder = a / "paper_ga" / "R3_B3"
    part = json.loads((folder / "partial_g2.json").read_text())
    assert part["generations_done"] == 2 and len(part["curve"]) == 2 and part["episodes_spent"] == 6 * 2 * 4
    assert not (folder / "result.json").exists()  # a partial result is not the scenario's result
    capsys.readouterr()
    assert paper_ga.main(["--run", str(a), *small, "--stop-after", "1"]) == 2  # generation 1's population is gone
    assert "at generation 2, past --stop-after 1" in capsys.readouterr().err
    assert paper_ga.main(["--run", str(a), *small]) == 0  # resumes at generation 2
    assert paper_ga.main(["--run", str(b), *small]) == 0  # uninterrupted
    resumed, whole = (json.loads((d / "paper_ga" / "R3_B3" / "result.json").read_text()) for d in (a, b))
    assert resumed["curve"][:2] == part["curve"] and resumed["generations_done"] == 3
    for k in ("curve", "methods", "comparisons"):
        assert resumed[k] == whole[k]
    assert (resumed["ga_generations_timed"], whole["ga_generations_timed"]) == (1, 3)


def test_the_terminal_table_rounds_intervals_once(capsys):
    """The printed table formats each interval from the result itself, not from the summary's 3-decimal rows:
    a bound of 0.74547 is 0.745 there, and rounding that again would print 0.74 where the report's page says 0.75."""
    from hdsl.cli._common import Ui
    from hdsl.cli.run_cmd import _print, summary_rows
    from hdsl.runtime.pipeline import METHODS

    method = {"top10_mean": 0.5, "top10_ci95": [0.4, 0.6], "best": 0.783203125,
              "best_ci95": [0.7454715627725407, 0.8167165197706278], "episodes": 512, "budget_episodes": 1}
    results = {(30, 1.5): {"blues": 45, "methods": {k: dict(method) for k in METHODS}, "ordering_holds": False}}
    rows = summary_rows(results)
    assert rows[0]["best_ci95"][0] == 0.745  # what the summary keeps, and why it cannot be formatted again
    _print(Ui(), rows, results)
    out = capsys.readouterr().out
    assert out.count("0.783 [0.75, 0.82]") == len(METHODS) and "[0.74," not in out
