"""The engagement simulator: config, chromosomes and the allocation rule, dynamics,
collisions, termination, determinism, batching, early termination and sharding.

The tables are the fakes of conftest.py (same interface as a compiled table)."""

import dataclasses
import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hdsl.runtime import chromosome as chrom
from hdsl.runtime import sim
from hdsl.runtime.chromosome import assign_red_groups, make_chromosome, random_population, squad_slots
from hdsl.runtime.config import ConfigError, SimConfig, load_config
from hdsl.compiler.prelude import STEER
from hdsl.runtime.sim import Cause

KEY = jax.random.key(7)


# ---------------------------------------------------------------- helpers


def hand_state(config, tables, blue_pos, red_pos, *, blue_alive=None, red_alive=None, blue_heading=None,
               red_heading=None, speed=0.08):
    """A state built by hand (one sub-team, every red allocated to it), and its chromosome."""
    del tables  # the constant tables need no genes
    n, r = len(blue_pos), len(red_pos)

    def team(pos, alive, heading, k):
        pos = jnp.asarray(pos, jnp.float32)
        heading = jnp.zeros(k, jnp.float32) if heading is None else jnp.asarray(heading, jnp.float32)
        alive = jnp.ones(k, bool) if alive is None else jnp.asarray(alive, bool)
        zeros = jnp.zeros(k, jnp.int32)
        return sim.Team(pos, heading, jnp.full(k, speed, jnp.float32), alive, pos, heading,
                        zeros, jnp.arange(k, dtype=jnp.int32), jnp.full(k, k, jnp.int32))

    ch = make_chromosome(np.zeros(n), np.zeros(n), np.zeros((n, 0)), np.zeros((n, 0)), n_reds=r)
    attackers = sim.Attackers(jnp.zeros(r, jnp.int32), jnp.zeros((r, 0), jnp.int32), jnp.zeros((r, 0), jnp.float32))
    s = sim.State(blue=team(blue_pos, blue_alive, blue_heading, n), red=team(red_pos, red_alive, red_heading, r),
                  attackers=attackers, target_alive=jnp.bool_(True), t=jnp.int32(0), done=jnp.bool_(False),
                  cause=jnp.int32(0), reds_destroyed=jnp.int32(0))
    return s, ch


def alive(team):
    return np.asarray(team.alive).tolist()


_step = jax.jit(sim.step, static_argnames=("tables", "config"))
_reset = jax.jit(sim.reset, static_argnames=("tables", "config"))
_resolve = jax.jit(sim.resolve_collisions, static_argnames=("config",))


# ---------------------------------------------------------------- config


class TestConfig:
    def test_defaults_are_valid_hashable_and_frozen(self):
        c = SimConfig()
        assert hash(c) == hash(SimConfig())
        from pydantic import ValidationError

        with pytest.raises(ValidationError):  # frozen
            c.dt = 1.0  # type: ignore[misc]
        assert c.red_spawn_radius == (0.75, 0.95)
        assert c.episode_seconds == pytest.approx(c.t_max * c.dt)

    def test_every_field_is_documented(self):
        for name, field in SimConfig.model_fields.items():
            assert field.description, name

    def test_load(self, tmp_path):
        p = tmp_path / "run.toml"
        p.write_text('[ga]\npopulation = 8\n\n[sim]\nt_max = 50\nwarehouses = [[0.0, 0.0], [0.2, 0.1]]\n')
        c = load_config(p)
        assert c.t_max == 50 and c.warehouses == ((0.0, 0.0), (0.2, 0.1))

    def test_no_sim_table_gives_defaults(self, tmp_path):
        p = tmp_path / "run.toml"
        p.write_text("[ga]\npopulation = 8\n")
        assert load_config(p) == SimConfig()

    @pytest.mark.parametrize("body,message", [
        ("[sim]\ndt = 0\n", "sim.dt: must be greater than 0"),
        ("[sim]\ndtt = 0.1\n", "sim.dtt: unknown field"),
        ("[sim]\nt_max = 'long'\n", "sim.t_max: must be a valid integer"),
        ("[sim]\nblue_min_speed = 0.5\n", "sim.blue_min_speed: must be <= blue_max_speed"),
        ("[sim]\ndt = 5.0\n", "sim.dt: too large"),
        ("[sim]\nwarehouses = []\n", "sim.warehouses:"),
        ("[sim]\nred_spawn_radius = [0.9, 0.5]\n", "sim.red_spawn_radius: must be [lo, hi]"),
        ("[sim]\ncollision_order = 'random'\n", "sim.collision_order:"),
        ("dt = 0.1\n", "dt: simulator settings belong in a [sim] table"),
        ("[sim\n", "invalid TOML"),
    ])
    def test_errors_name_the_file_and_the_field(self, tmp_path, body, message):
        p = tmp_path / "bad.toml"
        p.write_text(body)
        with pytest.raises(ConfigError) as exc:
            load_config(p)
        assert str(exc.value).startswith(f"{p}: ")
        assert message in str(exc.value)

    def test_missing_file(self, tmp_path):
        with pytest.raises(ConfigError, match="no such file"):
            load_config(tmp_path / "nope.toml")


# ---------------------------------------------------------------- chromosomes and the allocation rule


class TestAllocation:
    def test_runs_of_bearing_order_in_squad_order(self):
        bearing = jnp.array([3.0, 0.5, 6.0, 1.0, 2.0])  # sorted: reds 1, 3, 4, 0, 2
        group, slot, size = assign_red_groups(bearing, jnp.array([2, 0, 3]))
        assert group.tolist() == [2, 0, 2, 0, 2]
        assert slot.tolist() == [1, 0, 2, 1, 0]
        assert size.tolist() == [3, 2, 3, 2, 3]

    def test_ties_go_by_index(self):
        group, slot, _ = assign_red_groups(jnp.array([1.0, 1.0, 1.0]), jnp.array([1, 2]))
        assert group.tolist() == [0, 1, 1] and slot.tolist() == [0, 0, 1]

    @pytest.mark.parametrize("seed", range(5))
    def test_property_contiguous_runs_of_the_right_sizes(self, seed):
        rng = np.random.default_rng(seed)
        r = int(rng.integers(1, 12))
        cuts = np.sort(rng.integers(0, r + 1, size=int(rng.integers(0, 4))))
        sizes = np.diff(np.concatenate([[0], cuts, [r]]))
        bearing = rng.uniform(0, 2 * np.pi, r).astype(np.float32)
        group, slot, size = map(np.asarray, assign_red_groups(jnp.asarray(bearing), jnp.asarray(sizes, jnp.int32)))
        assert np.bincount(group, minlength=len(sizes)).tolist() == sizes.tolist()
        order = np.argsort(bearing, kind="stable")
        assert np.all(np.diff(group[order]) >= 0)  # groups are contiguous runs, in squad order
        for g in range(len(sizes)):
            members = order[group[order] == g]
            assert slot[members].tolist() == list(range(len(members)))
            assert np.all(size[members] == sizes[g])

    def test_leftover_reds_go_to_the_last_group(self):
        group, _, _ = assign_red_groups(jnp.array([0.1, 0.2, 0.3]), jnp.array([1, 1]))
        assert group.tolist() == [0, 1, 1]

    def test_squad_slots(self):
        slot, size = squad_slots(jnp.array([1, 0, 1, 1, 0]))
        assert slot.tolist() == [0, 0, 1, 2, 1] and size.tolist() == [3, 2, 3, 3, 2]

    def test_reset_applies_the_rule(self, tables, config):
        ch = make_chromosome(np.zeros(4), np.arange(4), np.zeros((4, 1)), np.zeros((4, 1)), n_reds=5,
                             squad=[0, 1, 1, 2], group_sizes=[2, 1, 2])
        s = _reset(KEY, ch, tables, config)
        rel = np.asarray(s.red.pos) - np.asarray(config.target)
        bearing = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi)
        want, _, _ = assign_red_groups(jnp.asarray(bearing, jnp.float32), ch.group_sizes)
        assert np.asarray(s.red.squad).tolist() == np.asarray(want).tolist()
        view = sim.team_view(s, "blue", config)
        assert np.asarray(view.foe_group).tolist() == np.asarray(want).tolist()
        assert np.asarray(sim.team_view(s, "red", config).foe_group).tolist() == [0, 1, 1, 2]
        assert np.asarray(view.slot).tolist() == [0, 0, 1, 0]
        assert np.asarray(view.squad_size).tolist() == [1, 2, 2, 1]


class TestWideningRing:
    """red_ring_reds = N: up to N reds present launch on the paper's ring; R > N on one sqrt(R / N) times wider."""

    def radii(self, tables, config, n_reds, present):
        ch = make_chromosome(np.zeros(2), np.arange(2), np.zeros((2, 1)), np.zeros((2, 1)), n_reds=n_reds,
                             group_sizes=[present])  # reds beyond sum(group_sizes) are absent (padding)
        s = _reset(KEY, ch, tables, config)
        rel = np.asarray(s.red.pos) - np.asarray(config.target)
        return np.hypot(rel[:, 0], rel[:, 1])[np.asarray(s.red.alive)]

    def test_beyond_n_the_ring_widens(self, tables, config):
        cfg = config.model_copy(update={"red_ring_reds": 10})
        lo, hi = cfg.red_spawn_radius
        r = self.radii(tables, cfg, 40, 40)
        assert np.all(r >= 2 * lo - 1e-5) and np.all(r <= 2 * hi + 1e-5)  # sqrt(40 / 10) = 2
        assert np.allclose(r, 2 * self.radii(tables, config, 40, 40), atol=1e-5)  # the same draws, scaled

    def test_padded_reds_do_not_widen_it(self, tables, config):
        cfg = config.model_copy(update={"red_ring_reds": 10})
        lo, hi = cfg.red_spawn_radius
        r = self.radii(tables, cfg, 40, 10)  # 10 present in a 40-red shape
        assert len(r) == 10 and np.all(r >= lo - 1e-6) and np.all(r <= hi + 1e-6)


class TestChromosome:
    def test_random_population(self):
        pop = random_population(KEY, 16, n_blues=3, n_reds=2, n_heuristics=4, n_int=2, n_float=1, n_warehouses=5)
        assert pop.batch_shape == (16,) and pop.igenes.shape == (16, 3, 2) and pop.n_reds == 2
        chrom.validate(pop, n_heuristics=4, n_int=2, n_float=1)
        assert int(pop.hid.max()) < 4 and int(pop.warehouse.max()) < 5
        assert 0.0 <= float(pop.fgenes.min()) and float(pop.fgenes.max()) < 1.0
        assert chrom.take(pop, 3).hid.tolist() == pop.hid[3].tolist()

    def test_stack_and_concat(self):
        a = chrom.random_chromosome(KEY, 2, 1, 4, 1, 1, 5)
        b = chrom.random_chromosome(jax.random.key(1), 3, 2, 4, 1, 1, 5)
        full = chrom.concat([a, b])
        assert full.n_blues == 5 and full.n_reds == 3
        assert full.squad.tolist() == [0, 0, 1, 1, 1] and full.group_sizes.tolist() == [1, 2]
        chrom.validate(full)
        assert chrom.stack([a, a]).batch_shape == (2,)
        with pytest.raises(ValueError, match="different numbers of reds"):
            chrom.stack([a, b])

    @pytest.mark.parametrize("change,message", [
        (dict(group_sizes=jnp.array([3], jnp.int32)), "must sum to n_reds"),
        (dict(squad=jnp.array([0, 1], jnp.int32)), "sub-team outside"),
        (dict(hid=jnp.array([0, 9], jnp.int32)), "heuristic index"),
        (dict(fgenes=jnp.zeros((2, 1), jnp.float64 if jax.config.x64_enabled else jnp.float16)), "dtype"),
    ])
    def test_validate_rejects(self, change, message):
        c = dataclasses.replace(chrom.random_chromosome(KEY, 2, 2, 4, 1, 1, 5), **change)
        with pytest.raises(ValueError, match=message):
            chrom.validate(c, n_heuristics=4)


# ---------------------------------------------------------------- launch and dynamics


def test_launch(tables, config):
    ch = make_chromosome(np.zeros(5), [0, 1, 2, 3, 9], np.zeros((5, 1)), np.zeros((5, 1)), n_reds=30)
    s = _reset(KEY, ch, tables, config)
    rel = np.asarray(s.red.pos) - np.asarray(config.target)
    dist = np.hypot(rel[:, 0], rel[:, 1])
    assert np.all((dist >= 0.75 - 1e-6) & (dist <= 0.95 + 1e-6))
    h = np.asarray(s.red.heading)
    heading_vec = np.stack([np.cos(h), np.sin(h)], axis=1)
    np.testing.assert_allclose(heading_vec, -rel / dist[:, None], atol=1e-5)  # at the target
    v = np.asarray(s.red.speed)
    assert np.all((v >= config.red_min_speed) & (v <= config.red_max_speed)) and v.std() > 0
    houses = np.asarray(config.warehouses, np.float32)
    np.testing.assert_allclose(np.asarray(s.blue.pos), houses[[0, 1, 2, 3, 9 % len(houses)]])
    assert np.all(np.asarray(s.blue.speed) == np.float32(config.blue_min_speed))
    assert int(s.t) == 0 and not bool(s.done) and bool(s.target_alive)


def test_launch_of_reds_does_not_depend_on_the_blue_team(tables, config):
    a = chrom.random_chromosome(KEY, 3, 4, 4, 1, 1, 5)
    b = chrom.random_chromosome(jax.random.key(99), 3, 4, 4, 1, 1, 5)
    sa, sb = _reset(KEY, a, tables, config), _reset(KEY, b, tables, config)
    np.testing.assert_array_equal(np.asarray(sa.red.pos), np.asarray(sb.red.pos))
    np.testing.assert_array_equal(np.asarray(sa.red.speed), np.asarray(sb.red.speed))


def test_step_applies_the_paper_dynamics(constant_tables, config):
    tables = constant_tables(blue=(STEER, (0.5, 0.3)), red=(STEER, (-1.0, -1.0)))
    s, ch = hand_state(config, tables, [(0.1, 0.2)], [(-0.6, 0.4)], blue_heading=[0.4], red_heading=[2.0],
                       speed=0.1)
    new = _step(KEY, s, ch, tables, config)
    dt = config.dt
    th = 0.4 + config.blue_turn_rate * 0.5 * dt
    v = min(0.1 + 0.3 * dt, config.blue_max_speed)
    assert float(new.blue.heading[0]) == pytest.approx(th, abs=1e-6)
    assert float(new.blue.speed[0]) == pytest.approx(v, abs=1e-6)
    np.testing.assert_allclose(np.asarray(new.blue.pos[0]),
                               [0.1 + v * math.cos(th) * dt, 0.2 + v * math.sin(th) * dt], atol=1e-6)
    assert float(new.red.heading[0]) == pytest.approx(2.0 - config.red_turn_rate * dt, abs=1e-6)
    assert float(new.red.speed[0]) == pytest.approx(max(0.1 - dt, config.red_min_speed), abs=1e-6)
    assert int(new.t) == 1 and not bool(new.done)


def test_dead_agents_never_move_or_act(constant_tables, config):
    tables = constant_tables(blue=(STEER, (1.0, 1.0)), red=(STEER, (1.0, 1.0)))
    # Blue 0 is dead and sits on red 0; red 1 is dead and sits on blue 1.
    s, ch = hand_state(config, tables, [(-0.5, 0.0), (0.0, 0.3)], [(-0.5, 0.0), (0.0, 0.3)],
                       blue_alive=[False, True], red_alive=[True, False], speed=0.06)
    new = _step(KEY, s, ch, tables, config)
    for before, after, dead in ((s.blue, new.blue, 0), (s.red, new.red, 1)):
        assert np.asarray(after.pos[dead]).tolist() == np.asarray(before.pos[dead]).tolist()
        assert float(after.heading[dead]) == float(before.heading[dead])
        assert float(after.speed[dead]) == float(before.speed[dead])
        assert not bool(after.alive[dead])
    assert alive(new.red) == [True, False] and alive(new.blue) == [False, True]  # the dead never collide
    assert np.asarray(new.blue.pos[1]).tolist() != np.asarray(s.blue.pos[1]).tolist()  # the living fly
    assert np.asarray(new.red.pos[0]).tolist() != np.asarray(s.red.pos[0]).tolist()


# ---------------------------------------------------------------- collisions


class TestCollisions:
    """resolve_collisions on hand-made states; reach = 0.03 blue-red, 0.095 red-target."""

    def resolve(self, tables, config, blue, red, **kw):
        s, _ = hand_state(config, tables, blue, red, **kw)
        return _resolve(s, config)

    def test_a_pair_destroys_each_other(self, constant_tables, config):
        out = self.resolve(constant_tables(), config, [(0.5, 0.5), (-0.5, 0.5)], [(0.52, 0.5), (0.0, -0.5)])
        assert alive(out.blue) == [False, True] and alive(out.red) == [False, True]
        assert int(out.reds_destroyed) == 1 and bool(out.target_alive)

    def test_just_out_of_reach_survives(self, constant_tables, config):
        out = self.resolve(constant_tables(), config, [(0.5, 0.5)], [(0.5 + 0.0301, 0.5)])
        assert alive(out.blue) == [True] and alive(out.red) == [True]

    def test_a_blue_touching_two_reds_takes_both(self, constant_tables, config):
        out = self.resolve(constant_tables(), config, [(0.5, 0.5), (-0.5, 0.5)], [(0.52, 0.5), (0.48, 0.5), (0, -0.5)])
        assert alive(out.blue) == [False, True] and alive(out.red) == [False, False, True]
        assert int(out.reds_destroyed) == 2

    def test_two_blues_touching_one_red_both_die(self, constant_tables, config):
        out = self.resolve(constant_tables(), config, [(0.52, 0.5), (0.48, 0.5)], [(0.5, 0.5), (0, -0.5)])
        assert alive(out.blue) == [False, False] and alive(out.red) == [False, True]

    def test_a_red_at_the_target_destroys_it_and_dies(self, constant_tables, config):
        out = self.resolve(constant_tables(), config, [(0.5, 0.5)], [(0.09, 0.0), (0.0, 0.5)])
        assert not bool(out.target_alive)
        assert alive(out.red) == [False, True] and int(out.reds_destroyed) == 0

    def test_intercept_first_saves_the_target(self, constant_tables, config):
        # red 0 touches both the blue and the target in the same step
        out = self.resolve(constant_tables(), config, [(0.11, 0.0)], [(0.09, 0.0), (0.0, 0.5)])
        assert bool(out.target_alive) and alive(out.red) == [False, True] and alive(out.blue) == [False]

    def test_target_first_loses_it(self, constant_tables, config):
        cfg = config.model_copy(update={"collision_order": "target_first"})
        out = self.resolve(constant_tables(), cfg, [(0.11, 0.0)], [(0.09, 0.0), (0.0, 0.5)])
        assert not bool(out.target_alive) and alive(out.red) == [False, True] and alive(out.blue) == [True]


class TestSweptCollisions:
    """collision_test = "swept": a blue-red pair meets if its closest approach during the step is within reach."""

    def cfg(self, config):
        return config.model_copy(update={"collision_test": "swept", "blue_radius": 0.005, "red_radius": 0.005})

    def resolve(self, tables, config, blue_from, red_from, blue_to, red_to):
        before, _ = hand_state(config, tables, blue_from, red_from)
        after, _ = hand_state(config, tables, blue_to, red_to)
        return jax.jit(sim.resolve_collisions, static_argnames=("config",))(after, config, before)

    def test_a_pair_that_crosses_within_a_step_meets(self, constant_tables, config):
        cfg = self.cfg(config)  # reach 0.01; the pair ends 0.04 apart, having passed through each other
        out = self.resolve(constant_tables(), cfg, [(0.50, 0.5)], [(0.56, 0.5)], [(0.55, 0.5)], [(0.51, 0.5)])
        assert alive(out.blue) == [False] and alive(out.red) == [False] and int(out.reds_destroyed) == 1
        sampled = _resolve(hand_state(cfg, constant_tables(), [(0.55, 0.5)], [(0.51, 0.5)])[0],
                           cfg.model_copy(update={"collision_test": "sampled"}))
        assert alive(sampled.blue) == [True]  # the end positions alone miss it

    def test_a_near_miss_beyond_reach_survives(self, constant_tables, config):
        cfg = self.cfg(config)  # closest approach 0.012 > 0.01
        out = self.resolve(constant_tables(), cfg, [(0.50, 0.5)], [(0.56, 0.512)], [(0.55, 0.5)], [(0.51, 0.512)])
        assert alive(out.blue) == [True] and alive(out.red) == [True]

    def test_a_pair_at_rest_is_the_sampled_test(self, constant_tables, config):
        cfg = self.cfg(config)
        out = self.resolve(constant_tables(), cfg, [(0.5, 0.5)], [(0.509, 0.5)], [(0.5, 0.5)], [(0.509, 0.5)])
        assert alive(out.blue) == [False] and alive(out.red) == [False]

    def test_swept_lifts_the_step_size_check(self, config):
        with pytest.raises(ValueError, match="too large"):
            SimConfig(scenario="dense-ring", blue_radius=0.002, red_radius=0.002)
        SimConfig(scenario="dense-ring", blue_radius=0.002, red_radius=0.002, collision_test="swept")


# ---------------------------------------------------------------- termination


class TestTermination:
    def run(self, tables, config, blue, red, **kw):
        s, ch = hand_state(config, tables, blue, red, **kw)
        new = _step(KEY, s, ch, tables, config)
        return new, sim.outcome(new)

    def test_reds_destroyed_is_a_win_even_if_the_last_blue_dies_too(self, constant_tables, config):
        new, out = self.run(constant_tables(), config, [(0.5, 0.5)], [(0.5, 0.5)])
        assert bool(new.done) and int(out.cause) == Cause.REDS_DESTROYED and bool(out.win)
        assert int(out.steps) == 1 and int(out.reds_destroyed) == 1 and int(out.blues_lost) == 1

    def test_target_hit_outranks_the_last_red_dying(self, constant_tables, config):
        # red 0 strikes the target while red 1 is intercepted: every red is dead, but the target fell
        new, out = self.run(constant_tables(), config, [(0.5, 0.5), (-0.5, -0.5)], [(0.05, 0.0), (0.5, 0.5)],
                            red_heading=[math.pi, 0.0])
        assert int(out.cause) == Cause.TARGET_HIT and not bool(out.win)
        assert not bool(new.target_alive) and not np.any(np.asarray(new.red.alive))

    def test_blues_destroyed(self, constant_tables, config):
        _, out = self.run(constant_tables(), config, [(0.5, 0.5)], [(0.5, 0.5), (-0.5, -0.6)])
        assert int(out.cause) == Cause.BLUES_DESTROYED and not bool(out.win)
        assert int(out.blues_lost) == 1 and int(out.reds_destroyed) == 1

    def test_timeout(self, constant_tables, config):
        cfg = config.model_copy(update={"t_max": 3})
        tables = constant_tables()
        s, ch = hand_state(cfg, tables, [(0.5, 0.5)], [(-0.6, -0.6)], blue_heading=[0.0], red_heading=[math.pi])
        causes = []
        for _ in range(4):
            s = _step(KEY, s, ch, tables, cfg)
            causes.append(int(s.cause))
        assert causes == [0, 0, Cause.TIMEOUT, Cause.TIMEOUT]
        assert int(s.t) == 3 and not bool(sim.outcome(s).win)

    def test_a_done_episode_stays_put(self, constant_tables, config):
        tables = constant_tables(blue=(STEER, (1.0, 1.0)), red=(STEER, (1.0, 1.0)))
        s, ch = hand_state(config, tables, [(0.5, 0.5), (0.1, 0.1)], [(0.5, 0.5)])
        done = _step(KEY, s, ch, tables, config)
        assert bool(done.done)
        again = _step(KEY, done, ch, tables, config)
        for a, b in zip(jax.tree_util.tree_leaves(done), jax.tree_util.tree_leaves(again)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------- whole episodes


@pytest.fixture(scope="module")
def batch_2v3(tables, config, make_seek_team):
    """400 episodes of three seek_nearest blues vs two reds, key KEY."""
    return sim.run_batch(KEY, make_seek_team(3, 2), 400, tables, config)


def test_outcomes_are_consistent(batch_2v3, config):
    o = jax.tree_util.tree_map(np.asarray, batch_2v3)
    assert np.all(o.cause != Cause.RUNNING)
    assert np.array_equal(o.win, o.cause == Cause.REDS_DESTROYED)
    assert np.all(o.reds_destroyed[o.win] == 2)
    assert np.all((o.steps >= 1) & (o.steps <= config.t_max))
    assert np.all(o.steps[o.cause != Cause.TIMEOUT] < config.t_max)
    assert np.all((o.blues_lost >= 0) & (o.blues_lost <= 3))
    assert np.all(o.blues_lost[o.cause == Cause.BLUES_DESTROYED] == 3)
    assert 0.05 < o.win.mean() < 0.95  # neither trivial nor hopeless (calibrated: docs/simulator.md)


def test_one_episode_alone_equals_the_same_episode_in_a_batch(batch_2v3, tables, config, make_seek_team):
    team = make_seek_team(3, 2)
    keys = sim.episode_keys(KEY, 400)
    for e in (0, 1, 57, 399):  # single episodes through the plain while_loop
        single = sim.run_episode(keys[e], team, tables, config)
        for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):
            assert getattr(single, field) == getattr(batch_2v3, field)[e], (e, field)


def test_same_key_same_result_other_key_other_result(batch_2v3, tables, config, make_seek_team):
    again = sim.run_batch(KEY, make_seek_team(3, 2), 400, tables, config)
    other = sim.run_batch(jax.random.key(8), make_seek_team(3, 2), 400, tables, config)
    assert np.array_equal(np.asarray(again.steps), np.asarray(batch_2v3.steps))
    assert np.array_equal(np.asarray(again.win), np.asarray(batch_2v3.win))
    assert not np.array_equal(np.asarray(other.steps), np.asarray(batch_2v3.steps))


def test_no_nan_in_state_over_random_episodes(tables, config):
    pop = random_population(jax.random.key(3), 16, n_blues=4, n_reds=3, n_heuristics=4, n_int=1, n_float=1,
                            n_warehouses=config.n_warehouses)
    keys = sim.episode_keys(jax.random.key(4), 16)
    for e in range(16):
        states = sim.trajectory(keys[e], chrom.take(pop, e), tables, config)  # leaves (T + 1, ...)
        for leaf in jax.tree_util.tree_leaves(states):
            if jnp.issubdtype(leaf.dtype, jnp.floating):
                assert np.all(np.isfinite(np.asarray(leaf)))
        done = np.asarray(states.done)
        assert done[-1]
        # once done, nothing moves any more: the step counter and every agent stay put
        first = int(done.argmax())
        assert np.all(np.asarray(states.t)[first:] == first)
        for team in (states.blue, states.red):
            pos = np.asarray(team.pos)
            assert np.all(pos[first:] == pos[first])
            live = np.asarray(team.alive)
            assert np.all(live[1:] <= live[:-1])  # the dead stay dead


# ---------------------------------------------------------------- populations


@pytest.fixture(scope="module")
def population(config):
    a = chrom.random_chromosome(jax.random.key(11), 3, 2, 4, 1, 1, config.n_warehouses)
    b = chrom.random_chromosome(jax.random.key(12), 3, 2, 4, 1, 1, config.n_warehouses)
    c = make_chromosome(np.zeros(3), [0, 1, 2], np.zeros((3, 1)), np.full((3, 1), 0.5), n_reds=2)
    return chrom.stack([a, a, b, c])


@pytest.fixture(scope="module")
def evaluation(population, tables, config):
    """The population over 16 episodes on a small pool: 5 slots refilled every 3 steps."""
    return sim.evaluate_population(KEY, population, 16, tables, config, chunk=5, block=3)


def test_population_shares_episodes(evaluation):
    o = jax.tree_util.tree_map(np.asarray, evaluation.outcomes)
    assert o.win.shape == (4, 16)
    np.testing.assert_allclose(np.asarray(evaluation.win_rate), o.win.mean(axis=1))
    for field in ("win", "steps", "cause"):
        assert np.array_equal(getattr(o, field)[0], getattr(o, field)[1])  # same team, same episodes
    assert not np.array_equal(o.steps[0], o.steps[2])


def test_results_do_not_depend_on_the_schedule(evaluation, batch_2v3):
    # Member 3 is the seek team of batch_2v3, whose 400 episodes ran at once (400 slots,
    # block 16) where here 64 items shared 5 slots refilled every 3 steps. Episode e is
    # the same episode whatever the batch, so the row is that batch's first 16 episodes.
    for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):
        assert np.array_equal(np.asarray(getattr(evaluation.outcomes, field))[3],
                              np.asarray(getattr(batch_2v3, field))[:16]), field



def test_a_block_runs_no_program_for_blues_that_cannot_act(population, tables, config):
    # sim._acting: at a block's start, a dead blue, or every blue of a finished slot, gets hid -1
    c = chrom.take(population, 0)
    state = sim.reset(KEY, c, tables, config)
    state = dataclasses.replace(state, blue=dataclasses.replace(state.blue, alive=state.blue.alive.at[1].set(False)))
    hid, want = np.asarray(sim._acting(c, state).hid), np.asarray(c.hid)
    assert hid[1] == -1 and np.array_equal(np.delete(hid, 1), np.delete(want, 1)) and np.all(want >= 0)
    assert np.all(np.asarray(sim._acting(c, dataclasses.replace(state, done=jnp.bool_(True))).hid) == -1)


def test_what_a_blue_that_cannot_act_would_do_changes_nothing(evaluation, population, tables, config, monkeypatch):
    # Every blue acting every step (the fake table clips hid -1 to program 0, so those intents differ)
    # gives the same outcomes as the pool's blocks, which run no program for the dead and the done.
    monkeypatch.setattr(sim, "_acting", lambda chromosome, state: chromosome)
    every = sim.evaluate_population(KEY, population, 16, tables, config, chunk=5, block=4)  # block 4: traced anew
    for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):
        assert np.array_equal(np.asarray(getattr(every.outcomes, field)),
                              np.asarray(getattr(evaluation.outcomes, field))), field


_SHARDED = """
import importlib.util, json, sys
import jax, numpy as np
spec = importlib.util.spec_from_file_location("fakes", sys.argv[1])
fakes = importlib.util.module_from_spec(spec); spec.loader.exec_module(fakes)
from hdsl.runtime import chromosome as chrom, sim
from hdsl.runtime.config import SimConfig
config = SimConfig(scenario="dense-ring")  # the config fixture's
a = chrom.random_chromosome(jax.random.key(11), 3, 2, 4, 1, 1, config.n_warehouses)
b = chrom.random_chromosome(jax.random.key(12), 3, 2, 4, 1, 1, config.n_warehouses)
c = chrom.make_chromosome(np.zeros(3), [0, 1, 2], np.zeros((3, 1)), np.full((3, 1), 0.5), n_reds=2)
pop = chrom.stack([a, a, b, c])
ev = sim.evaluate_population(jax.random.key(7), pop, 16, fakes.fake_tables(), config, chunk=6)
# a work list of 11 real items and 2 idle ones (13: not a multiple of the 4 devices)
members, episodes = np.array(%s), np.array(%s)
keys = sim.episode_keys(jax.random.key(7), 16)[episodes]
items = sim.evaluate_items(keys, np.concatenate([members, [-1, -1]]), pop, fakes.fake_tables(), config, slots=5)
print(json.dumps({"devices": jax.device_count(),
                  **{f: np.asarray(getattr(ev.outcomes, f)).astype(int).tolist()
                     for f in ("win", "steps", "cause", "reds_destroyed", "blues_lost")},
                  "items_steps": np.asarray(items.steps).astype(int).tolist()}))
"""
_ITEM_MEMBERS = [3, 0, 2, 2, 1, 3, 0, 1, 2, 3, 3]
_ITEM_EPISODES = [0, 5, 15, 2, 7, 9, 1, 1, 14, 3, 12]
_SHARDED = _SHARDED % (_ITEM_MEMBERS, _ITEM_EPISODES + [0, 0])


def test_sharded_over_four_devices_matches_one(evaluation):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    conftest = Path(__file__).with_name("conftest.py")
    run = subprocess.run([sys.executable, "-c", textwrap.dedent(_SHARDED), str(conftest)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["devices"] == 4
    for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):
        assert got[field] == np.asarray(getattr(evaluation.outcomes, field)).astype(int).tolist(), field
    # an explicit work list dealt over the devices (padded to a multiple of 4) gives each item its own episode
    steps = np.asarray(evaluation.outcomes.steps)
    assert got["items_steps"][:11] == [int(steps[m, e]) for m, e in zip(_ITEM_MEMBERS, _ITEM_EPISODES)]
    assert len(got["items_steps"]) == 13


# ---------------------------------------------------------------- inputs and views


def test_inputs_that_do_not_fit_the_tables_are_rejected(tables, config):
    wide = make_chromosome(np.zeros(2), np.zeros(2), np.zeros((2, 3)), np.zeros((2, 1)), n_reds=1)
    with pytest.raises(ValueError, match="do not fit the blue table"):
        sim.run_episode(KEY, wide, tables, config)
    bad_hid = make_chromosome(np.full(2, 4), np.zeros(2), np.zeros((2, 1)), np.zeros((2, 1)), n_reds=1)
    with pytest.raises(ValueError, match="heuristic index"):
        sim.run_batch(KEY, bad_hid, 4, tables, config)
    with pytest.raises(ValueError, match="red_program"):
        sim.default_attackers(2, tables.red, config.model_copy(update={"red_program": "loiter"}))


def test_views(tables, config, make_seek_team):
    s = _step(KEY, _reset(KEY, make_seek_team(3, 2), tables, config), make_seek_team(3, 2), tables, config)
    blue, red = sim.team_view(s, "blue", config), sim.team_view(s, "red", config)
    assert float(blue.t) == pytest.approx(config.dt)  # seconds, not steps
    assert float(blue.max_speed) == pytest.approx(config.blue_max_speed)
    assert float(blue.foe_max_speed) == pytest.approx(config.red_max_speed)
    assert float(red.turn_rate) == pytest.approx(config.red_turn_rate)
    np.testing.assert_array_equal(np.asarray(blue.foe_pos), np.asarray(red.pos))
    np.testing.assert_allclose(np.asarray(blue.vel),
                               np.asarray(s.blue.speed)[:, None] * np.stack([np.cos(np.asarray(s.blue.heading)),
                                                                             np.sin(np.asarray(s.blue.heading))], 1),
                               atol=1e-7)


# ---------------------------------------------------------------- defaults and tables


class _Spec:
    def __init__(self, type, lo, hi, default):
        self.type, self.lo, self.hi, self.default = type, lo, hi, default


class _TableWithParams:
    names = ("a", "b")
    n_int = 2
    n_float = 1
    params = ((_Spec("int", 2, 6, 5), _Spec("float", -1.0, 3.0, 2.0), _Spec("int", 0, 1, 1)), ())


def test_default_genes_decode_to_the_declared_defaults():
    ig, fg = chrom.default_genes(_TableWithParams(), 0)
    assert 2 + ig[0] % (6 - 2 + 1) == 5 and 0 + ig[1] % 2 == 1
    assert -1.0 + 4.0 * fg[0] == pytest.approx(2.0)
    ig, fg = chrom.default_genes(_TableWithParams(), 1)  # no params: neutral genes
    assert ig.tolist() == [0, 0] and fg.tolist() == [0.5]


def test_red_program_is_found_by_name_path_or_as_the_only_program(tables, config):
    red = tables.red  # one program, "sinusoid"
    for program in (None, "sinusoid", "attackers/sinusoid.hdsl", "elsewhere/my_attacker.hdsl"):
        att = sim.default_attackers(3, red, config.model_copy(update={"red_program": program}))
        assert att.hid.tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="not in the attacker table"):
        sim.default_attackers(3, _TableWithParams(), config.model_copy(update={"red_program": "c.hdsl"}))


def test_tables_compare_by_their_tables(tables):
    assert sim.Tables(tables.blue, tables.red) == tables
    assert hash(sim.Tables(tables.blue, tables.red)) == hash(tables)
    assert sim.Tables(tables.red, tables.blue) != tables

    class Unhashable:
        __hash__ = None

    u = Unhashable()
    assert sim.Tables(u, u) == sim.Tables(u, u) and sim.Tables(u, u) != sim.Tables(Unhashable(), u)
    hash(sim.Tables(u, u))


def test_homogeneous_evaluation(evaluation, tables, config):
    # program 0 (seek_nearest) for every blue at warehouses 0, 1, 2 is population member 3
    rates = sim.evaluate_table_homogeneous(tables.blue, 2, 3, 16, 7, red_table=tables.red, config=config,
                                           chunk=5, block=3)
    assert len(rates) == len(tables.blue.names) and all(0.0 <= r <= 1.0 for r in rates)
    assert rates[0] == pytest.approx(float(evaluation.win_rate[3]))


@pytest.mark.slow
def test_with_the_shipped_heuristics_and_attacker(config):
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths

    blue = build_table(paths=[str(p) for p in library_paths()])
    tables = sim.Tables(blue, sim.default_red_table())
    pop = random_population(jax.random.key(5), 8, n_blues=3, n_reds=2, n_heuristics=len(blue.names),
                            n_int=blue.n_int, n_float=blue.n_float, n_warehouses=config.n_warehouses)
    ev = sim.evaluate_population(KEY, pop, 32, tables, config, chunk=64)
    o = jax.tree_util.tree_map(np.asarray, ev.outcomes)
    assert np.all(o.cause != Cause.RUNNING) and np.array_equal(o.win, o.cause == Cause.REDS_DESTROYED)
    assert np.mean(o.steps < config.t_max) > 0.95
    one = sim.run_episode(sim.episode_keys(KEY, 32)[5], chrom.take(pop, 2), tables, config)
    assert int(one.steps) == int(o.steps[2, 5]) and bool(one.win) == bool(o.win[2, 5])
    states = sim.trajectory(KEY, chrom.take(pop, 0), tables, config)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(states)
               if jnp.issubdtype(x.dtype, jnp.floating))
    rates = sim.evaluate_table_homogeneous(blue, 2, 3, 32, 0, config=config)
    assert len(rates) == len(blue.names) and max(rates) > 0.3


def test_draws_drawn_at_launch_equal_draws_hashed_every_step():
    """reset stores each team's draw uniforms (State.blue_draws / red_draws); stepping
    with them gives bit-for-bit the states of stepping with the episode keys, as before."""
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths

    blue = build_table(paths=[str(p) for p in library_paths()])
    tables = sim.Tables(blue, sim.default_red_table())
    config = SimConfig()
    pop = random_population(jax.random.key(0), 1, 6, 4, len(blue.names), blue.n_int, blue.n_float, 5)
    c = chrom.take(pop, 0)
    c = dataclasses.replace(c, hid=c.hid.at[:3].set(blue.index("circle")))  # circle draws its radius
    key = jax.random.key(3)
    s = sim.reset(key, c, tables, config)
    assert s.blue_draws.shape[0] == 6 and s.red_draws.shape[0] == 4
    s0 = dataclasses.replace(s, blue_draws=None, red_draws=None)
    step = jax.jit(lambda s: sim.step(key, s, c, tables, config))
    for _ in range(40):
        s, s0 = step(s), step(s0)
    for a, b in zip(jax.tree_util.tree_leaves(dataclasses.replace(s, blue_draws=None, red_draws=None)),
                    jax.tree_util.tree_leaves(s0)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
