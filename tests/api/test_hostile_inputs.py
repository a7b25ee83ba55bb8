"""Hostile input to teams and simulations: team files, ``hdsl.team`` and ``hdsl.simulate``
arguments of the wrong type, range, name or shape. Every one is refused with a
``UserError`` (a located message; the CLI exits 2), never a traceback or a bare
``ValueError``, and no table of the wrong kind gives a silent result.

The valid combinations are left to the other tests (they compile the simulator);
these run nothing but the checks, so they stay fast."""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import hdsl
from hdsl.runtime import teams
from hdsl.runtime.chromosome import Chromosome, make_chromosome
from hdsl.runtime.config import SimConfig
from hdsl.runtime.sim import Tables, check_inputs

FAST = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def tables():
    blue = hdsl.compile(builtin=True)
    red = hdsl.attacker()
    sub = blue.subset(["circle", "chase"])  # same programs, another order: a team's indices mean other heuristics
    return blue, red, sub


def _raises_user_error(call):
    """Run `call`; return its result, or None when it raised a UserError with a message.
    Anything else (a bare ValueError, a TypeError, a KeyError) fails the test."""
    try:
        return call()
    except hdsl.UserError as exc:
        assert str(exc).strip(), "a UserError with no message"
        return None


SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=6))
JUNK = st.recursive(SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                                          max_size=3), max_leaves=6)
NAMES = st.sampled_from(["chase", "circle", "straight", "predictive_interception", "chse", "", "sinusoid"])
PARAMS = st.dictionaries(st.sampled_from(["pick", "radius", "lead", "nosuch", "speed"]), JUNK | st.integers(-3, 8),
                         max_size=3)
AGENT = st.fixed_dictionaries(
    {"heuristic": NAMES | JUNK},
    optional={"params": PARAMS | JUNK, "warehouse": st.integers(-1, 4) | JUNK, "squad": st.integers(-1, 2) | JUNK,
              "extra": JUNK})
TEAM_DOC = st.one_of(
    st.fixed_dictionaries({"agents": st.lists(AGENT, max_size=3)},
                          optional={"groups": st.lists(st.integers(-1, 3), max_size=3) | JUNK}),
    JUNK)


def _fits_or_refused(chrom, blue):
    if chrom is not None:  # accepted: then it really is a team for this table
        assert isinstance(chrom, Chromosome)
        check_inputs(chrom, Tables(blue, hdsl.attacker()))


@FAST
@given(doc=TEAM_DOC, reds=st.integers(-2, 3))
def test_team_files_are_accepted_or_refused_with_a_located_message(tables, tmp_path_factory, doc, reds):
    blue = tables[0]
    path = tmp_path_factory.mktemp("team") / "t.json"
    path.write_text(json.dumps(doc))
    try:
        chrom = teams.load_team_file(str(path), blue, reds, 3)
    except hdsl.UserError as exc:
        assert str(exc).startswith(f"{path}: ") or "reds" in str(exc)
        chrom = None
    _fits_or_refused(chrom, blue)


SPECS = st.one_of(st.sampled_from(["chase", "chase:1, circle", "chase:9", "chse", "", ",", "chase:x"]),
                  st.lists(NAMES, max_size=3), TEAM_DOC, JUNK)
REDS = st.sampled_from([-2, 0, 1, 2, True, 1.5, "3", None, 10**6])


@FAST
@given(spec=SPECS, which=st.sampled_from(["blue", "red", "sub", None, "chase"]), reds=REDS)
def test_hdsl_team_is_refused_with_a_user_error(tables, spec, which, reds):
    blue, red, sub = tables
    arg = {"blue": blue, "red": red, "sub": sub}.get(which, which)
    assume(reds != 10**6 or not isinstance(spec, str))  # a million reds: a valid, if big, team
    chrom = _raises_user_error(lambda: hdsl.team(spec, arg, reds=reds))
    if chrom is not None:
        assert which in ("blue", "sub") and type(reds) is int and reds >= 1
        _fits_or_refused(chrom, arg)


@FAST
@given(team=st.sampled_from(["good", "for_sub", "hand_built_bad", "population", "chase", None, 3]),
       blue=st.sampled_from(["blue", "red", "sub", None, "chase"]),
       red=st.sampled_from([None, "red", "blue", "sinusoid"]),
       episodes=st.sampled_from([1, 0, -1, "1", 1.0, True, None]),
       seed=st.sampled_from([0, -1, "0", 1.5, None]),
       sim=st.sampled_from([None, "default", "quick", {}]))
def test_hdsl_simulate_refuses_every_bad_argument(tables, team, blue, red, episodes, seed, sim):
    blue_t, red_t, sub = tables
    tabs = {"blue": blue_t, "red": red_t, "sub": sub}
    good = hdsl.team("chase", blue_t, reds=1)
    teams_ = {"good": good, "for_sub": hdsl.team("circle", sub, reds=1),
              "hand_built_bad": make_chromosome([len(blue_t.names) + 3], [0], [[0] * blue_t.n_int], [[0.5] * blue_t.n_float],
                                                n_reds=1),
              "population": make_chromosome([[1]], [[0]], [[[0] * blue_t.n_int]], [[[0.5] * blue_t.n_float]], n_reds=1)}
    valid = (team == "good" and blue == "blue" and red in (None, "red") and type(episodes) is int and episodes >= 1
             and type(seed) is int and seed >= 0 and sim in (None, "default"))
    assume(not valid)  # the valid runs compile the simulator: tests/api/test_api.py runs them
    kwargs = {"red": tabs.get(red, red), "episodes": episodes, "seed": seed,
              "sim": SimConfig() if sim == "default" else sim}
    result = _raises_user_error(lambda: hdsl.simulate(teams_.get(team, team), tabs.get(blue, blue), **kwargs))
    assert result is None, f"a silent result from bad input: {team, blue, red, episodes, seed, sim}"


def test_a_defender_table_as_attackers_is_refused(tables):
    blue, red, _ = tables
    team = hdsl.team("chase", blue, reds=1)
    with pytest.raises(hdsl.UserError, match=r"red: expected an attacker table \(hdsl.attacker\(...\)\), got a defender table"):
        hdsl.simulate(team, blue, red=blue)
    with pytest.raises(hdsl.UserError, match=r"blue: expected a defender table .* got an attacker table \(sinusoid\)"):
        hdsl.simulate(team, red)
    with pytest.raises(hdsl.UserError, match="red: expected an attacker table"):
        hdsl.render(team, blue, "unused", red=blue)


def test_a_team_for_another_table_is_refused(tables):
    blue, _, sub = tables
    with pytest.raises(teams.TeamError, match="built for another defender table"):
        hdsl.simulate(hdsl.team("circle", sub, reds=1), blue)
    other = make_chromosome([len(blue.names)], [0], [[0] * blue.n_int], [[0.5] * blue.n_float], n_reds=1)
    with pytest.raises(teams.TeamError, match="does not fit this defender table"):
        hdsl.simulate(other, blue)
    narrow = make_chromosome([0], [0], [[0] * 3], [[0.5] * 3], n_reds=1)
    with pytest.raises(teams.TeamError, match=r"genes \(3 int, 3 float per blue\) do not fit the blue table"):
        hdsl.simulate(narrow, blue)


def test_hdsl_team_takes_a_list_of_names_and_says_what_reds_must_be(tables):
    blue = tables[0]
    t = hdsl.team(["chase", "circle:1"], blue, reds=3)
    assert [blue.names[int(h)] for h in t.hid] == ["chase", "circle"] and [int(w) for w in t.warehouse] == [0, 1]
    with pytest.raises(teams.TeamError, match=r"^reds must be >= 1, got -2$"):
        hdsl.team("chase", blue, reds=-2)
    with pytest.raises(teams.TeamError, match="expected 'heuristic\\[:warehouse\\], ...', a list of such names"):
        hdsl.team(42, blue, reds=3)
    with pytest.raises(teams.TeamError, match=r"agents\[0\]: param pick: expected an integer in 0..4, got 'one'"):
        hdsl.team({"agents": [{"heuristic": "chase", "params": {"pick": "one"}}]}, blue, reds=3)
