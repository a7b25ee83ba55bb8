"""Stage 2 DP: held against brute-force enumeration of every allocation."""

from __future__ import annotations

import functools
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hdsl.runtime.dp import (
    Allocation,
    ArgumentError,
    InfeasibleError,
    TableError,
    check_table,
    fewest_blues,
    load_table,
    operation_count,
    paper_bound,
    smooth,
    solve,
    unmeasured,
    validate,
    value_curve,
)

DP_SOURCE = Path(__file__).resolve().parents[2] / "runtime" / "dp.py"


# --------------------------------------------------------------------------- #
# Oracles
# --------------------------------------------------------------------------- #


def partitions(n: int, k: int, largest: int | None = None):
    """Every partition of n into parts <= k, parts non-increasing."""
    largest = k if largest is None else largest
    if n == 0:
        yield ()
        return
    for first in range(min(n, largest), 0, -1):
        for rest in partitions(n - first, k, first):
            yield (first,) + rest


def brute_force(p, reds, blues, k, b_max, use_all=True) -> dict[tuple, float]:
    """All distinct multisets of groups -> their value, by enumerating every
    partition of the reds and every assignment of blues to its parts."""
    out: dict[tuple, float] = {}
    for parts in partitions(reds, k):
        for bs in itertools.product(range(1, b_max + 1), repeat=len(parts)):
            if (sum(bs) == blues) if use_all else (sum(bs) <= blues):
                groups = tuple(sorted(zip(parts, bs), reverse=True))
                if any(math.isnan(p[r - 1][b - 1]) for r, b in groups):
                    continue  # a cell never measured: the DP leaves it out
                out[groups] = math.prod(p[r - 1][b - 1] for r, b in groups)
    return out


def plain_recurrence(p, reds, blues, k, b_max) -> float:
    """The textbook recurrence over sequences (no canonical order), in log space."""
    logp = np.log(p)

    @functools.lru_cache(maxsize=None)
    def f(R, B):
        if R == 0:
            return 0.0 if B == 0 else -math.inf
        best = -math.inf
        for r in range(1, min(k, R) + 1):
            for b in range(1, min(b_max, B) + 1):
                best = max(best, logp[r - 1, b - 1] + f(R - r, B - b))
        return best

    return f(reds, blues)


def check_against_brute(p, reds, blues, k, b_max, top, use_all=True):
    truth = brute_force(p, reds, blues, k, b_max, use_all)
    got = solve(p, reds, blues, k=k, b_max=b_max, top=top, use_all=use_all)
    want = sorted(truth.values(), reverse=True)[:top]
    assert len(got) == len(want)
    assert [a.value for a in got] == pytest.approx(want, rel=1e-9, abs=1e-300)
    assert len({a.groups for a in got}) == len(got), "allocations repeat a multiset"
    for a in got:
        assert a.groups in truth
        assert a.value == pytest.approx(truth[a.groups], rel=1e-12, abs=1e-300)
        assert a.groups == tuple(sorted(a.groups, reverse=True))
        assert a.reds == reds
        assert a.blues == blues if use_all else a.blues <= blues
        assert all(1 <= r <= k and 1 <= b <= b_max for r, b in a.groups)
    return got, truth


@st.composite
def problems(draw, values=None):
    k = draw(st.integers(1, 4))
    b_max = draw(st.integers(1, 4))
    if values is None:
        cell = st.floats(0.01, 1.0, allow_nan=False)
    else:
        cell = st.sampled_from(values)
    p = np.array(draw(st.lists(st.lists(cell, min_size=b_max, max_size=b_max), min_size=k, max_size=k)))
    reds = draw(st.integers(1, 6))
    blues = draw(st.integers(-(-reds // k), reds * b_max))
    top = draw(st.integers(1, 12))
    return p, reds, blues, k, b_max, top


SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- #
# Exactness
# --------------------------------------------------------------------------- #


@SETTINGS
@given(problems())
def test_top_m_matches_brute_force(problem):
    p, reds, blues, k, b_max, top = problem
    check_against_brute(p, reds, blues, k, b_max, top)


@SETTINGS
@given(problems(values=[0.25, 0.5, 1.0]))
def test_top_m_with_many_ties_is_distinct_and_exact(problem):
    p, reds, blues, k, b_max, top = problem
    check_against_brute(p, reds, blues, k, b_max, top)


@SETTINGS
@given(problems(values=[0.0, 0.5, 1.0]))
def test_zero_cells_still_give_allocations(problem):
    # A cell of exactly 0 is log -inf; those allocations are worthless but exist.
    p, reds, blues, k, b_max, top = problem
    check_against_brute(p, reds, blues, k, b_max, top)


NAN = float("nan")


@SETTINGS
@given(problems(values=[NAN, 0.3, 0.7, 1.0]))
def test_unmeasured_cells_are_left_out(problem):
    # A NaN cell was never measured: no allocation may use it, and a request only such cells could
    # serve is infeasible, saying so (before, smoothing scored every one (0+1)/(0+2) = 0.5).
    p, reds, blues, k, b_max, top = problem
    if np.isnan(p).all():
        with pytest.raises(TableError, match="no cell was measured"):
            solve(p, reds, blues, k=k, b_max=b_max, top=top)
        return
    if not brute_force(p, reds, blues, k, b_max):
        with pytest.raises(InfeasibleError, match="could only be served by cells that were never measured"):
            solve(p, reds, blues, k=k, b_max=b_max, top=top)
        return
    got, _ = check_against_brute(p, reds, blues, k, b_max, top)
    assert not any(np.isnan(p[r - 1, b - 1]) for a in got for r, b in a.groups)


def test_unmeasured_cells_from_counts_and_nulls(tmp_path):
    wins = np.zeros((3, 4))
    n = np.zeros((3, 4))
    wins[1, 2], n[1, 2] = 30, 40  # only 2R×3B measured
    assert np.isnan(smooth(wins, n)).sum() == 11 and smooth(wins, n)[1, 2] == pytest.approx(31 / 42)
    f = write(tmp_path / "t.json", {"p": np.where(n > 0, wins / np.maximum(n, 1), 0).tolist(),
                                    "wins": wins.tolist(), "episodes": n.tolist()})
    p, meta = load_table(f)
    assert unmeasured(p) == [(r, b) for r in range(1, 4) for b in range(1, 5) if (r, b) != (2, 3)]
    assert meta["unmeasured"] == [list(c) for c in unmeasured(p)]
    assert [a.groups for a in solve(p, 4, 6, top=3)] == [((2, 3), (2, 3))]  # not 0.5 from (0+1)/(0+2)
    with pytest.raises(InfeasibleError, match=r"10 attackers and exactly 13 defenders could only be served by cells "
                                              r"that were never measured .*; the measured cells are 2R×3B"):
        solve(p, 10, 13, k=3)
    assert value_curve(p, 4, [5, 6]) == [(5, None), (6, solve(p, 4, 6)[0])]
    with pytest.raises(ArgumentError, match="never measured"):
        validate(p, [(1, 1)])
    p2, meta2 = load_table(write(tmp_path / "u.json", {"p": [[None, 0.5], [0.25, None]]}))
    assert meta2["unmeasured"] == [[1, 1], [2, 2]]
    assert solve(p2, 1, 2)[0].groups == ((1, 2),) and solve(p2, 2, 1)[0].groups == ((2, 1),)
    with pytest.raises(InfeasibleError, match="never measured"):
        solve(p2, 2, 2)  # 2R×2B or two 1R×1B: both unmeasured
    with pytest.raises(TableError, match="no cell was measured"):
        load_table(write(tmp_path / "v.json", {"wins": [[0, 0]], "episodes": 0}))


@SETTINGS
@given(problems())
def test_at_most_b_matches_brute_force(problem):
    p, reds, blues, k, b_max, top = problem
    check_against_brute(p, reds, blues, k, b_max, top, use_all=False)


def test_top_larger_than_the_number_of_allocations_returns_them_all():
    p = np.random.default_rng(3).uniform(0.1, 1.0, (3, 3))
    truth = brute_force(p, 5, 6, 3, 3)
    got = solve(p, 5, 6, k=3, b_max=3, top=1000)
    assert len(got) == len(truth)
    assert {a.groups for a in got} == set(truth)
    assert [a.log_value for a in got] == sorted((a.log_value for a in got), reverse=True)


@pytest.mark.parametrize("seed", range(5))
def test_best_equals_plain_recurrence_at_larger_sizes(seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.05, 1.0, (5, 8))
    reds, blues = int(rng.integers(15, 30)), int(rng.integers(30, 45))
    best = solve(p, reds, blues)[0]
    assert best.log_value == pytest.approx(plain_recurrence(p, reds, blues, 5, 8), rel=1e-12)
    assert (best.reds, best.blues) == (reds, blues)


def test_top1_is_the_head_of_top_m():
    p = np.random.default_rng(11).uniform(0.05, 1.0, (5, 8))
    one = solve(p, 23, 31, top=1)
    many = solve(p, 23, 31, top=7)
    assert one == many[:1]
    assert len(many) == 7


def test_defaults_k_and_b_max_from_the_table():
    p = np.random.default_rng(5).uniform(0.05, 1.0, (2, 3))
    got = solve(p, 5, 7, top=50)
    truth = brute_force(p, 5, 7, 2, 3)
    assert len(got) == len(truth)
    assert all(r <= 2 and b <= 3 for a in got for r, b in a.groups)


def test_smaller_k_and_b_max_restrict_the_groups():
    p = np.random.default_rng(6).uniform(0.05, 1.0, (5, 8))
    got = solve(p, 9, 12, k=2, b_max=3, top=20)
    assert all(r <= 2 and b <= 3 for a in got for r, b in a.groups)
    check_against_brute(p, 9, 12, 2, 3, 20)


def test_tiny_products_are_ranked_in_log_space():
    # ~100 groups of ~1e-5: every product underflows to 0.0, yet the ranking is exact.
    p = np.array([[1e-5, 2e-5], [5e-6, 3e-5]])
    got = solve(p, 150, 200, top=5)
    assert all(a.value == 0.0 for a in got)
    assert all(math.isfinite(a.log_value) for a in got)
    logs = [a.log_value for a in got]
    assert logs == sorted(logs, reverse=True) and len(set(logs)) == len(logs)
    assert got[0].log_value == pytest.approx(plain_recurrence(p, 150, 200, 2, 2), rel=1e-12)
    for a in got:
        recomputed = math.fsum(math.log(p[r - 1, b - 1]) for r, b in a.groups)
        assert a.log_value == pytest.approx(recomputed, rel=1e-12)


def test_known_answer():
    # One strong (2 reds, 3 blues) cell: 6 reds and 9 blues should be three of them.
    p = np.full((2, 3), 0.1)
    p[1, 2] = 0.9
    best = solve(p, 6, 9)[0]
    assert best.groups == ((2, 3), (2, 3), (2, 3))
    assert best.value == pytest.approx(0.9**3)
    assert best.to_json() == {"value": best.value, "groups": [[2, 3], [2, 3], [2, 3]]}


def test_ties_prefer_fewer_defenders_when_idle_allowed():
    p = np.ones((1, 3))  # every allocation wins for sure
    best = solve(p, 2, 6, use_all=False)[0]
    assert best.blues == 2 and best.value == 1.0


# --------------------------------------------------------------------------- #
# Curve, fewest blues, validate
# --------------------------------------------------------------------------- #


def test_value_curve_matches_solve_for_each_b():
    p = np.random.default_rng(8).uniform(0.05, 1.0, (5, 8))
    blues = [*range(0, 30), 95, 96, 97, 98]  # 12 reds: feasible for 3..96 defenders
    curve = value_curve(p, 12, blues)
    assert [b for b, _ in curve] == blues
    for b, best in curve:
        if b < 3 or b > 12 * 8:
            assert best is None
        else:
            assert best is not None and best == solve(p, 12, b)[0]


def test_value_curve_at_most_b_is_a_running_max():
    p = np.random.default_rng(9).uniform(0.05, 1.0, (5, 8))
    curve = value_curve(p, 7, range(1, 70), use_all=False)
    values = [best.value if best else 0.0 for _, best in curve]
    assert values == sorted(values)
    exact = [plain_recurrence(p, 7, b, 5, 8) for b in range(70)]
    for b, best in curve[1:]:
        assert best.log_value == pytest.approx(max(exact[: b + 1]), rel=1e-12)


def test_value_curve_empty_range_and_no_attackers():
    p = np.full((2, 2), 0.5)
    assert value_curve(p, 3, []) == []
    with pytest.raises(InfeasibleError):
        value_curve(p, 0, range(1, 4))


def test_fewest_blues_is_the_first_b_reaching_the_target():
    rng = np.random.default_rng(10)
    p = np.sort(rng.uniform(0.05, 1.0, (4, 6)), axis=1)
    for target in (0.01, 0.2, 0.5, 0.8):
        got = fewest_blues(p, 6, target)
        reachable = [b for b in range(2, 37) if plain_recurrence(p, 6, b, 4, 6) >= math.log(target)]
        assert got == (reachable[0] if reachable else None)


def test_fewest_blues_none_when_unreachable():
    p = np.full((2, 3), 0.5)
    assert fewest_blues(p, 4, 0.99) is None
    assert fewest_blues(p, 1, 0.5) == 1
    with pytest.raises(ValueError, match="target_rate"):
        fewest_blues(p, 4, 1.5)


def test_validate_recomputes_and_rescoring_with_another_table():
    rng = np.random.default_rng(12)
    p, q = rng.uniform(0.05, 1.0, (5, 8)), rng.uniform(0.05, 1.0, (5, 8))
    for a in solve(p, 17, 25, top=5):
        assert validate(p, a) == pytest.approx(a.value, rel=1e-12)
        assert validate(q, a) == pytest.approx(math.prod(q[r - 1, b - 1] for r, b in a.groups))
    assert validate(p, [(2, 3), (1, 1)]) == pytest.approx(p[1, 2] * p[0, 0])


@pytest.mark.parametrize("groups", [[(6, 1)], [(1, 9)], [(2, 2), (3, 0)], [(0, 1)]])
def test_validate_rejects_groups_outside_the_table(groups):
    with pytest.raises(ValueError, match="outside the table"):
        validate(np.full((5, 8), 0.5), groups)


def test_validate_rejects_empty_allocation_and_malformed_groups():
    with pytest.raises(ValueError, match="at least one group"):
        validate(np.full((5, 8), 0.5), [])
    for bad in [(1, 2, 3)], [("1", 2)], [(1.5, 2)], [3]:
        with pytest.raises(ValueError, match="not a \\(reds, blues\\) pair of integers"):
            validate(np.full((5, 8), 0.5), bad)


def test_huge_top_is_refused_before_allocating():
    with pytest.raises(ValueError, match="ask for fewer allocations"):
        solve(np.full((5, 8), 0.5), 100, 150, top=10**6)


# --------------------------------------------------------------------------- #
# Allocation, smooth, counts
# --------------------------------------------------------------------------- #


def test_allocation_is_canonical_and_a_multiset():
    a = Allocation(groups=((2, 3), (5, 1), (2, 4)), value=0.25)
    b = Allocation(groups=((2, 4), (2, 3), (5, 1)), value=0.25)
    assert a.groups == ((5, 1), (2, 4), (2, 3))
    assert a == b and hash(a) == hash(b)
    assert (a.reds, a.blues) == (9, 8)
    assert a.describe() == "5R×1B + 2R×4B + 2R×3B"
    assert a.to_json() == {"value": 0.25, "groups": [[5, 1], [2, 4], [2, 3]]}
    assert json.loads(json.dumps(a.to_json())) == a.to_json()
    assert a.log_value == pytest.approx(math.log(0.25))
    assert Allocation(groups=((1, 1),), value=0.0).log_value == -math.inf
    assert Allocation(groups=((5, 8),) * 3 + ((1, 1),), value=1.0).describe(compact=True) == "3×(5R×8B) + 1R×1B"
    with pytest.raises(ValueError):
        Allocation(groups=((0, 1),), value=1.0)


def test_smooth():
    wins = np.array([[0, 5], [10, 3]])
    n = np.array([[10, 10], [10, 8]])
    assert smooth(wins, n) == pytest.approx((wins + 1) / (n + 2))
    assert smooth(wins, 10) == pytest.approx((wins + 1) / 12)
    assert (smooth(wins, n) > 0).all() and (smooth(wins, n) < 1).all()
    plain = [[0.1, 0.2], [0.3, 0.4]]
    assert smooth(plain) == pytest.approx(np.array(plain))
    with pytest.raises(TableError, match="wins out of only"):
        smooth(np.array([[5]]), np.array([[4]]))
    with pytest.raises(TableError, match="shape"):
        smooth(np.zeros((2, 2)), np.ones((2, 3)))


def test_operation_count_and_paper_bound():
    def by_hand(R, B, k, b_max):
        return sum(min(k, r) * min(b_max, b) for r in range(1, R + 1) for b in range(1, B + 1))

    for args in [(100, 150, 5, 8), (3, 2, 5, 8), (1, 1, 1, 1), (10, 13, 5, 8)]:
        assert operation_count(*args) == by_hand(*args)
        assert operation_count(*args) <= args[0] * args[1] * args[2] * args[3]
    assert paper_bound(100, 150) == 100**3 * 150**3


# --------------------------------------------------------------------------- #
# Errors
# --------------------------------------------------------------------------- #


def test_infeasible_too_few_defenders():
    with pytest.raises(InfeasibleError) as exc:
        solve(np.full((5, 8), 0.5), 10, 1)
    assert str(exc.value) == "10 attackers need at least 2 groups of at most 5, but only 1 defender is available"
    assert isinstance(exc.value, ValueError)
    with pytest.raises(InfeasibleError, match="only 3 defenders"):
        solve(np.full((2, 8), 0.5), 7, 3)
    with pytest.raises(InfeasibleError, match="no defender"):
        solve(np.full((5, 8), 0.5), 1, 0)


def test_infeasible_too_many_defenders_unless_idle_allowed():
    p = np.full((5, 8), 0.5)
    with pytest.raises(InfeasibleError, match="cannot all be used"):
        solve(p, 2, 17)
    best = solve(p, 2, 17, use_all=False)[0]
    assert best.blues <= 16


def test_infeasible_no_attackers():
    with pytest.raises(InfeasibleError, match="at least 1 attacker"):
        solve(np.full((5, 8), 0.5), 0, 3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"k": 6}, "k=6 but the table only has 5 rows"),
        ({"b_max": 9}, "b_max=9 but the table only has 8 columns"),
        ({"k": 0}, "k must be at least 1"),
        ({"top": 0}, "top must be at least 1"),
        ({"top": 2.5}, "top must be an integer"),
    ],
)
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        solve(np.full((5, 8), 0.5), 4, 6, **kwargs)


@pytest.mark.parametrize(
    "table, message",
    [
        ([], "empty"),
        ([[]], "row 1 is empty"),
        ([[0.1, 0.2], [0.3]], "row 2 has 1 entries, expected 2"),
        ([[0.1, 1.5]], r"row 1, column 2 \(1 red vs 2 blues\) is 1.5, outside \[0, 1\]"),
        ([[float("nan")]], "not a finite number"),
        ([[-0.1]], "outside"),
        (np.zeros((2, 2, 2)), "2-D"),
    ],
)
def test_check_table_rejects_bad_arrays(table, message):
    with pytest.raises(TableError, match=message):
        check_table(table)


def test_dp_module_does_not_import_jax():
    code = (
        "import importlib.util, sys\n"
        f"spec = importlib.util.spec_from_file_location('dp_alone', {str(DP_SOURCE)!r})\n"
        "mod = importlib.util.module_from_spec(spec); sys.modules['dp_alone'] = mod\n"
        "spec.loader.exec_module(mod)\n"
        "assert 'jax' not in sys.modules, 'runtime/dp.py imported jax'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --------------------------------------------------------------------------- #
# load_table
# --------------------------------------------------------------------------- #


def write(path: Path, obj) -> Path:
    path.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return path


def test_load_table_file_and_meta(tmp_path):
    f = write(tmp_path / "t.json", {"p": [[0.5, 0.75], [0.25, 0.5]], "heuristics_hash": "abc"})
    p, meta = load_table(f)
    assert p.dtype == np.float64 and p.tolist() == [[0.5, 0.75], [0.25, 0.5]]
    assert meta == {"heuristics_hash": "abc", "path": str(f), "smoothed": False, "unmeasured": []}


def test_load_table_smooths_counts(tmp_path):
    wins, n = [[3, 10], [0, 4]], [[10, 10], [10, 10]]
    p, meta = load_table(write(tmp_path / "t.json", {"p": [[0.3, 1.0], [0.0, 0.4]], "wins": wins, "episodes": n}))
    assert p == pytest.approx((np.array(wins) + 1) / (np.array(n) + 2))
    assert meta["smoothed"] is True
    p2, _ = load_table(write(tmp_path / "u.json", {"wins": wins, "episodes": 10}))
    assert p2 == pytest.approx(p)


def test_load_table_run_directory(tmp_path):
    (tmp_path / "stage1").mkdir()
    write(tmp_path / "stage1" / "ptable.json", {"p": [[0.5]]})
    p, meta = load_table(tmp_path)
    assert p.tolist() == [[0.5]]
    assert meta["path"] == str(tmp_path / "stage1" / "ptable.json")


@pytest.mark.parametrize(
    "content, message",
    [
        ({"p": [[0.1, 0.2, 0.3, 0.4], [0.1, 0.2, 0.3]]}, "table.json: row 2 has 3 entries, expected 4"),
        ({"p": [[0.1, 1.2]]}, r"table.json: row 1, column 2 \(1 red vs 2 blues\) is 1.2, outside \[0, 1\]"),
        ('{"p": [[0.1, NaN]]}', "row 1, column 2 .* is nan, not a finite number"),
        ('{"p": [[Infinity]]}', "is inf, not a finite number"),
        ({"p": [[0.1, "x"]]}, "is 'x', not a number"),
        ({"p": [[True]]}, "is True, not a number"),
        ({"p": []}, "table.json: is empty"),
        ({"p": [0.5]}, "row 1 must be a list of numbers"),
        ({"p": {"a": 1}}, "must be a list of rows"),
        ([[0.5]], 'expected a JSON object with a "p" key, got a JSON array'),
        ({"q": [[0.5]]}, 'no "p" key'),
        ({"wins": [[1]]}, "has 'wins' but no 'episodes'"),
        ({"wins": [[5]], "episodes": [[4]]}, "5 wins out of only 4 episodes"),
        ({"wins": [[1, 2]], "episodes": [[4]]}, "shape"),
        ({"wins": [[-1]], "episodes": 4}, "'wins' row 1, column 1 .* outside"),
        ('{"p": [[0.1, 0.2],\n  [0.3, ]]}', r"table.json:2:9: invalid JSON"),
        ("", r"table.json:1:1: invalid JSON"),
    ],
)
def test_load_table_errors_name_the_file_and_the_problem(tmp_path, content, message):
    f = write(tmp_path / "table.json", content)
    with pytest.raises(TableError, match=message) as exc:
        load_table(f)
    assert str(f) in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_load_table_missing_file(tmp_path):
    with pytest.raises(TableError, match="nope.json: no such file"):
        load_table(tmp_path / "nope.json")


def test_load_table_run_directory_without_stage1(tmp_path):
    with pytest.raises(TableError, match="is a directory but has no stage1/ptable.json"):
        load_table(tmp_path)


def test_load_table_not_utf8(tmp_path):
    f = tmp_path / "t.json"
    f.write_bytes(b'{"p": [[0.5\xff]]}')
    with pytest.raises(TableError, match="not UTF-8.*expected a JSON win-rate table .* or a run folder"):
        load_table(f)


def test_load_table_of_an_npz_says_what_is_expected(tmp_path):
    f = tmp_path / "library.npz"
    np.savez(f, wins=np.zeros(3))
    with pytest.raises(TableError, match=r"library.npz: a zip or .npz archive .*, not a JSON table; expected a JSON "
                                         r"win-rate table .* or a run folder \(with stage1/ptable.json\)"):
        load_table(f)
