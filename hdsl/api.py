"""The public Python API: ``import hdsl``.

A small layer over the same code ``hdslc`` runs. ``import hdsl`` is cheap: the
language front end, JAX and the simulator are imported by the first call that
needs them. Bad files, settings, teams, tables and arguments raise
``hdsl.UserError`` (its message says what and where: the same messages
``hdslc`` prints); an ``hdsl.InternalError`` or any other exception is a bug in
hdsl. Arrays built by hand (a ``Chromosome`` of the wrong shape) get the
simulator's own ``ValueError``.

The pieces, in the order of a study::

    lib = hdsl.load(["my.hdsl"])            # check: diagnostics are values
    blue = hdsl.compile(["my.hdsl"], builtin=True)   # a HeuristicTable
    team = hdsl.team("chase:0, my_heuristic:1", blue, reds=3)
    res = hdsl.simulate(team, blue, episodes=200)    # win rate, outcomes
    hdsl.render(team, blue, "out/")                 # PNGs (and a GIF) of one episode
    cfg = hdsl.config("quick", overrides=["ga.generations=3"])
    s1 = hdsl.evolve(cfg, "runs/s1", cells=[(2, 3)])  # Stage 1 on some cells
    best = hdsl.allocate(s1["ptable"]["p"], reds=10, blues=13, top=3)  # Stage 2
    results = hdsl.run(cfg, "runs/full")            # Stages 1-4 and the baselines

``hdsl.prompt``, ``hdsl.ingest``, ``hdsl.generate`` and ``hdsl.evolve_library``
are the LLM tooling (docs/llm.md). docs/api.md is generated from these docstrings
(``python -m hdsl.docs_api``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence

from hdsl.dsl.errors import HdslError, InternalError, UserError

if TYPE_CHECKING:  # pragma: no cover - types only; the imports are deferred at run time
    from hdsl.compiler.table import HeuristicTable
    from hdsl.dsl.checker import CheckedProgram
    from hdsl.dsl.diagnostics import Diagnostic
    from hdsl.dsl.frontend import FrontEnd
    from hdsl.runtime.chromosome import Chromosome
    from hdsl.runtime.config import SimConfig
    from hdsl.runtime.dp import Allocation
    from hdsl.llm.evolve import EvolveResult, EvolveSettings
    from hdsl.llm.generate import GenerateReport
    from hdsl.llm.ingest import Outcome as IngestOutcome
    from hdsl.runtime.render import Trace
    from hdsl.runtime.runconfig import RunConfig
    from hdsl.runtime.sim import Outcome

PathLike = str | Path
Progress = Callable[..., None]  # progress(event: str, **info)


# ----------------------------------------------------------------- the language


@dataclass(frozen=True)
class Library:
    """Checked ``.hdsl`` programs, every error found on the way, and the warnings.

    ``programs`` are the programs that checked, in file then declaration order
    (a file with an error contributes none); ``diagnostics`` are values, never
    raised: call ``raise_for_errors()`` or ``compile()`` to turn them into a
    ``DiagnosticError``."""

    front: FrontEnd

    def __repr__(self) -> str:
        errors = sum(d.severity == "error" for d in self.diagnostics)
        names = ", ".join(self.names[:6]) + (f", ... ({len(self.names)} in all)" if len(self.names) > 6 else "")
        return (f"Library({len(self.sources)} file{'s' * (len(self.sources) != 1)}, programs [{names}], "
                f"{errors} error{'s' * (errors != 1)})")

    @property
    def programs(self) -> tuple[CheckedProgram, ...]:
        """The programs that checked, in file then declaration order."""
        return self.front.programs

    @property
    def diagnostics(self) -> tuple[Diagnostic, ...]:
        """Every diagnostic (located: path, span, message, code), in file order."""
        return self.front.diagnostics

    @property
    def warnings(self) -> tuple[Diagnostic, ...]:
        """Warnings on the programs that checked (an unused param, draw or let: ``[unused]``).
        They never make ``ok`` false or ``compile()`` fail; ``hdslc check --strict`` fails on them."""
        return self.front.warnings

    @property
    def sources(self) -> Mapping[str, str]:
        """The text of every file read, by path."""
        return self.front.sources

    @property
    def names(self) -> tuple[str, ...]:
        """The programs' names, in order."""
        return tuple(cp.name for cp in self.programs)

    @property
    def ok(self) -> bool:
        """True when there is no error (warnings do not count)."""
        return self.front.ok

    def report(self) -> str:
        """The errors and warnings rendered as ``hdslc check`` prints them, with its summary line."""
        from hdsl.dsl.diagnostics import render, summary

        diags = list(self.diagnostics) + list(self.warnings)
        lines = [render(d, self.sources.get(d.path)) for d in diags]
        return "\n".join(lines + [summary(diags, self.front.n_files)])

    def raise_for_errors(self) -> None:
        """Raise ``DiagnosticError`` (a ``UserError``) with every diagnostic, if any."""
        self.front.raise_for_errors()

    def compile(self, kind: str = "heuristic") -> HeuristicTable:
        """The programs of one kind (``"heuristic"`` or ``"attacker"``) compiled into a
        ``HeuristicTable``. Raises ``DiagnosticError`` if anything failed to check, a
        ``UserError`` when no program is of that kind."""
        from hdsl.compiler.table import HeuristicTable, check_kind, programs_of_kind

        check_kind(kind)
        self.raise_for_errors()
        return HeuristicTable(programs_of_kind(self.programs, kind, list(self.sources)))


def _inputs(paths: PathLike | Iterable[PathLike], builtin: bool) -> list[str]:
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[str] = []
    if builtin:
        from hdsl.heuristics import library_paths

        out += [str(p) for p in library_paths()]
    for p in paths:
        path = Path(p)
        out += sorted(str(x) for x in path.rglob("*.hdsl")) if path.is_dir() else [str(path)]
    return unique_paths(out)


def unique_paths(paths: Iterable[str]) -> list[str]:
    """`paths` in order, each file once: two spellings of one file (a relative and an
    absolute path, a symlink) are one load, the first spelling kept."""
    seen: set[str] = set()
    out = []
    for p in paths:
        key = os.path.realpath(p)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out


def load(paths: PathLike | Iterable[PathLike] = (), *, sources: Sequence[tuple[str, str]] = (), builtin: bool = False) -> Library:
    """Read, parse and check ``.hdsl`` files (a directory means every ``.hdsl`` under
    it) and/or ``(path, text)`` pairs; ``builtin=True`` puts the shipped library
    first. A file named twice (by ``builtin=True`` and a folder, or by two spellings
    of its path) is read once. Program names must be unique across all of them.
    Never raises for bad input: look at ``Library.diagnostics``."""
    from hdsl.dsl.frontend import check_paths

    return Library(check_paths(_inputs(paths, builtin), sources))


def check(text: str, path: str = "<string>") -> list[Diagnostic]:
    """The diagnostics of one file's text ([] when it checks)."""
    from hdsl.dsl.frontend import check_text

    return check_text(text, path)[1]


def compile(paths: PathLike | Iterable[PathLike] = (), *, sources: Sequence[tuple[str, str]] = (), builtin: bool = False,
            kind: str = "heuristic") -> HeuristicTable:  # noqa: A001 - the API's verb
    """Check and compile programs of one kind (``"heuristic"`` or ``"attacker"``) into
    a ``HeuristicTable``, the object the simulator runs. ``builtin=True`` puts the
    shipped library first (a file named twice is read once); with no input at all, the shipped library (or, for
    ``kind="attacker"``, the default attacker). Raises ``DiagnosticError`` (a
    ``UserError``) with every diagnostic; a ``UserError`` for a ``kind`` that is
    neither, or no program of that kind."""
    from hdsl.compiler.table import check_kind

    check_kind(kind)
    if not builtin and not sources and not _inputs(paths, False):
        if kind == "attacker":
            return attacker()
        builtin = True
    return load(paths, sources=sources, builtin=builtin).compile(kind)


def attacker(name_or_path: str = "sinusoid") -> HeuristicTable:
    """The attacker table: a shipped attacker by name (``heuristics/attackers/``) or
    an ``.hdsl`` file."""
    from hdsl.heuristics import attacker_path

    path = name_or_path if name_or_path.endswith(".hdsl") else str(attacker_path(name_or_path))
    if not Path(path).is_file():
        raise UserError(f"{name_or_path}: no such attacker (a shipped name like 'sinusoid', or an .hdsl file)")
    return load([path]).compile("attacker")


def source(table: HeuristicTable) -> str:
    """The standalone Python module of a table (what ``hdslc compile -o`` writes): it
    imports with jax alone."""
    return table.source


# ----------------------------------------------------------------- running


def config(preset: str | None = "quick", path: PathLike | None = None, overrides: Sequence[str] = (),
           seed: int | None = None) -> RunConfig:
    """The run configuration: a preset (``"quick"``, ``"paper"`` or None for the
    defaults), then a TOML file, then ``"KEY=VALUE"`` overrides in TOML syntax
    (``"ga.generations=4"``), then the seed; validated once. Raises ``ConfigError``
    naming the setting."""
    from hdsl.runtime.runconfig import load_run_config

    return load_run_config(preset, None if path is None else str(path), list(overrides), seed)


def use_cpu_cores() -> int:
    """Ask JAX for one CPU device per core (``HDSL_CPU_DEVICES`` to choose), as
    ``hdslc run`` does; call it before anything starts JAX. Returns the count."""
    from hdsl.runtime.devices import use_cpu_cores as _use

    return _use()


def use_compile_cache() -> str | None:
    """Keep compiled simulator programs on disk for later runs, as ``hdslc run``
    does (``HDSL_COMPILE_CACHE``: a folder, or ``off``; default
    ``~/.cache/hdsl/xla``); call it before the first simulation. Results are the
    same with and without it. Returns the folder, or None where nothing was
    turned on (off, or JAX's own cache already configured)."""
    from hdsl.runtime.compile_cache import use_compile_cache as _use

    folder = _use()
    return None if folder is None else str(folder)


def _sim(sim: SimConfig | None) -> SimConfig:
    from hdsl.runtime.config import SimConfig

    if sim is None:
        return SimConfig()
    if not isinstance(sim, SimConfig):
        raise UserError(f"sim must be a SimConfig (hdsl.SimConfig(), or hdsl.config(...).sim), got {type(sim).__name__}")
    return sim


_KIND_HINT = {"heuristic": "a defender table (hdsl.compile(...))", "attacker": "an attacker table (hdsl.attacker(...))"}


def _table(table: Any, kind: str, arg: str) -> HeuristicTable:
    """`table` when it is a compiled table of `kind`; else UserError naming the argument."""
    from hdsl.compiler.table import HeuristicTable

    if not isinstance(table, HeuristicTable):
        raise UserError(f"{arg}: expected {_KIND_HINT[kind]}, got {type(table).__name__}")
    if table.kind != kind:
        raise UserError(f"{arg}: expected {_KIND_HINT[kind]}, got {_KIND_HINT[table.kind].split(' (')[0]} "
                        f"({', '.join(table.names)})")
    return table


# The table each team hdsl.team() built was built for, by id(team): (weak reference, table hash).
_TEAM_TABLES: dict[int, tuple[Any, str]] = {}


def _remember(chrom: Chromosome, blue: HeuristicTable) -> Chromosome:
    import weakref

    key = id(chrom)
    _TEAM_TABLES[key] = (weakref.ref(chrom, lambda _ref: _TEAM_TABLES.pop(key, None)), blue.hash)
    return chrom


def team(spec: str | Sequence[str] | Mapping[str, Any], blue: HeuristicTable, reds: int, *,
         sim: SimConfig | None = None) -> Chromosome:
    """A blue team facing ``reds`` attackers, from ``"heuristic[:warehouse], ..."``
    or a list of such names (default parameters), or a mapping as in a ``hdslc sim
    --team-file`` JSON file (``{"agents": [{"heuristic", "warehouse", "params",
    "squad"}], "groups": [...]}``). Raises ``TeamError`` for an unknown heuristic,
    parameter or warehouse, a bad value, or ``reds`` < 1."""
    from hdsl.runtime import teams

    blue = _table(blue, "heuristic", "blue")
    reds = teams.check_reds(reds)
    n_wh = _sim(sim).n_warehouses
    if isinstance(spec, str):
        chrom = teams.parse_team(spec, blue, reds, n_wh)
    elif isinstance(spec, Mapping):
        chrom = teams.from_json(dict(spec), blue, reds, n_wh)
    elif isinstance(spec, (list, tuple)) and spec and all(isinstance(x, str) for x in spec):
        if any("," in x for x in spec):
            raise teams.TeamError(f"team: a list holds one 'heuristic[:warehouse]' per defender, got {list(spec)!r}")
        chrom = teams.parse_team(", ".join(spec), blue, reds, n_wh)
    else:
        raise teams.TeamError(
            "team: expected 'heuristic[:warehouse], ...', a list of such names, or a mapping "
            f'{{"agents": [...], "groups": [...]}}, got {type(spec).__name__} {spec!r:.60}')
    return _remember(chrom, blue)


def _fits(team: Any, blue: HeuristicTable, red: HeuristicTable) -> None:
    """Raise TeamError unless `team` is one chromosome that runs on `blue`."""
    from hdsl.runtime.chromosome import Chromosome
    from hdsl.runtime.sim import Tables, check_inputs
    from hdsl.runtime.teams import TeamError

    if not isinstance(team, Chromosome):
        raise TeamError(f"team: expected a team from hdsl.team(...), got {type(team).__name__}")
    made = _TEAM_TABLES.get(id(team))
    if made is not None and made[0]() is team and made[1] != blue.hash:
        raise TeamError(f"team: it was built for another defender table than this one ({', '.join(blue.names)}); "
                        "build it with hdsl.team(..., blue) for the table you simulate")
    if team.batch_shape != ():
        raise TeamError(f"team: expected one team, got a population of shape {team.batch_shape}")
    try:
        check_inputs(team, Tables(blue, red))
    except ValueError as exc:
        raise TeamError(f"team: does not fit this defender table ({', '.join(blue.names)}): {exc}; "
                        "build it with hdsl.team(..., blue) for the table you simulate") from None


def _int_arg(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise UserError(f"{name} must be an integer >= {lo}, got {value!r}")
    if value < lo:
        raise UserError(f"{name} must be >= {lo}, got {value}")
    return value


@dataclass(frozen=True)
class Simulation:
    """The results of one team over ``episodes`` episodes. ``outcomes.cause`` is an
    int array of ``hdsl.Cause`` values (an ``IntEnum``: ``REDS_DESTROYED`` 1,
    ``TARGET_HIT`` 2, ``BLUES_DESTROYED`` 3, ``TIMEOUT`` 4; ``hdsl.Cause(int(c))``
    names one); ``causes`` counts them by name."""

    win_rate: float
    wins: int
    episodes: int
    outcomes: Outcome  # leaves (E,): win, steps, cause, reds_destroyed, blues_lost

    @property
    def causes(self) -> dict[str, int]:
        """How many episodes ended for each reason, by ``hdsl.Cause`` name (causes that never occurred left out)."""
        import numpy as np

        from hdsl.runtime.sim import Cause

        counts = np.bincount(np.asarray(self.outcomes.cause).ravel(), minlength=len(Cause))
        return {c.name: int(counts[c]) for c in Cause if counts[c]}

    def __repr__(self) -> str:
        return (f"Simulation(win_rate={self.win_rate:.3f}, wins={self.wins}, episodes={self.episodes}, "
                f"causes={self.causes})")


def simulate(team: Chromosome, blue: HeuristicTable, *, red: HeuristicTable | None = None, episodes: int = 100,
             seed: int = 0, sim: SimConfig | None = None) -> Simulation:
    """Run one team over ``episodes`` episodes (episode e has key fold_in(key(seed), e),
    the same for every team: common random numbers). ``red`` defaults to the
    shipped attacker, ``sim`` to the calibrated ``SimConfig()``. Raises ``UserError``
    for a table of the wrong kind (a defender table as ``red``), a team that does not
    fit ``blue`` (``TeamError``) or a bad argument."""
    import jax
    import numpy as np

    from hdsl.runtime.sim import Tables, run_batch

    blue = _table(blue, "heuristic", "blue")
    red = attacker() if red is None else _table(red, "attacker", "red")
    episodes = _int_arg("episodes", episodes, 1)
    seed = _int_arg("seed", seed, 0)
    sim = _sim(sim)
    _fits(team, blue, red)
    out = run_batch(jax.random.key(seed), team, episodes, Tables(blue, red), sim)
    wins = int(np.asarray(out.win).sum())
    return Simulation(wins / episodes, wins, episodes, out)


def difficulty(blue: HeuristicTable | None = None, *, red: HeuristicTable | None = None, sim: SimConfig | None = None,
               reds: Sequence[int] = (5, 10, 20, 30, 50, 100), ratios: Sequence[float] = (1.0, 1.3, 1.5),
               population: int = 48, episodes: int = 64, seed: int = 0) -> list:
    """The difficulty curve (``hdslc difficulty``): for each R in ``reds`` and B/R in
    ``ratios``, the win rates of a random population (mean; top 10% and best chosen on
    half the episodes, reported on the other half) and of every program of ``blue``
    (default: the shipped library) as a homogeneous team, on the same episodes.
    A list of rows, ``hdsl.runtime.difficulty.Row`` (reds, blues, ratio, policy, win, lo, hi,
    episodes, kills_per_loss, steps); ``hdsl.runtime.difficulty.check_monotone(rows)`` lists
    every rise with R beyond the intervals (none: the scenario gets no easier as it grows)."""
    from hdsl.runtime.difficulty import difficulty_curve

    if any(not isinstance(r, int) or isinstance(r, bool) or r < 1 for r in reds):
        raise UserError(f"reds: every value must be a whole number >= 1, got {list(reds)}")
    if any(not isinstance(q, (int, float)) or isinstance(q, bool) or not q > 0 for q in ratios):
        raise UserError(f"ratios: every value must be a number > 0, got {list(ratios)}")
    if population < 1 or episodes < 2:
        raise UserError(f"population must be >= 1 and episodes >= 2, got {population} and {episodes}")
    blue = compile(builtin=True) if blue is None else blue
    return difficulty_curve(blue, red or attacker(), _sim(sim), reds=tuple(reds), ratios=tuple(ratios),
                            population=population, episodes=episodes, seed=seed)


def marginal_screen(table: HeuristicTable, candidates: Sequence[str], *, base: Sequence[str] | None = None,
                    red: HeuristicTable | None = None, sim: SimConfig | None = None, settings: Any = None,
                    progress: Any = None) -> Any:
    """What each candidate adds to a library (``hdslc llm screen --marginal``; docs/llm.md,
    "Marginal screening"): on a few small cells, a short Stage 1 GA with the ``base``
    programs of ``table`` alone and with base + each candidate, on common random numbers,
    and the lift in held-out P with a paired interval that includes the GA's run-to-run
    variation. ``table`` holds the base and every candidate (e.g.
    ``hdsl.compile("cands/", builtin=True)``); ``base`` defaults to every program of
    ``table`` that is not a candidate. ``settings``: a
    ``MarginalSettings`` or a mapping of its fields (cells,
    population, generations, episodes, heldout_episodes, replicates, seed). Returns a
    ``MarginalResult`` (``candidates``: each a ``CandidateLift`` with lift, lo, hi,
    pick_rate, verdict; ``base``: the library's own scoreboard; ``episodes``). Raises
    ``UserError`` for an unknown name or bad settings."""
    from hdsl.runtime.marginal import MarginalSettings, marginal_screen as _screen

    table = _table(table, "heuristic", "table")
    if isinstance(candidates, str):
        candidates = [candidates]
    candidates = list(candidates)
    base = [n for n in table.names if n not in candidates] if base is None else list(base)
    if settings is None or isinstance(settings, Mapping):
        try:
            settings = MarginalSettings(**dict(settings or {}))
        except TypeError as exc:
            raise UserError(f"settings: {exc}") from None
    elif not isinstance(settings, MarginalSettings):
        raise UserError(f"settings must be a MarginalSettings or a mapping, got {type(settings).__name__}")
    settings.check()
    return _screen(table, base, candidates, _sim(sim), attacker() if red is None else _table(red, "attacker", "red"),
                   settings, progress=progress)


@dataclass(frozen=True)
class Rendering:
    """One recorded episode and the pictures drawn from it. ``trace.cause`` is an
    ``hdsl.Cause`` (``trace.cause.name``, e.g. ``"TARGET_HIT"``); ``trace.win``,
    ``trace.end_step``, ``trace.reds_destroyed`` and ``trace.blues_lost`` say the rest."""

    trace: Trace
    paths: tuple[Path, ...]

    def __repr__(self) -> str:
        return f"Rendering({self.trace!r}, paths={[str(p) for p in self.paths]})"


def render(team: Chromosome, blue: HeuristicTable, out_dir: PathLike, *, red: HeuristicTable | None = None, seed: int = 0,
           sim: SimConfig | None = None, gif: bool = True, stem: str = "episode") -> Rendering:
    """Record one episode (key(seed)) and draw it into ``out_dir``: the launch and a
    later moment as PNGs and, with ``gif``, an animation (what ``hdslc sim`` writes).
    Raises ``StorageError`` (a ``UserError``) when ``out_dir`` is not a directory."""
    import jax

    from hdsl.runtime import render as R
    from hdsl.runtime.sim import Tables

    from hdsl.runtime.storage import check_folder

    blue = _table(blue, "heuristic", "blue")
    red = attacker() if red is None else _table(red, "attacker", "red")
    seed = _int_arg("seed", seed, 0)
    sim = _sim(sim)
    _fits(team, blue, red)
    check_folder(out_dir)  # before the episode is recorded: a file in the way is refused at once
    tr = R.record(jax.random.key(seed), team, Tables(blue, red), sim)
    return Rendering(tr, tuple(R.render_all(tr, Path(out_dir), stem=stem, gif=gif)))


def _tables(cfg: RunConfig, blue: HeuristicTable | None, red: HeuristicTable | None):
    """The blue table (default: the shipped library) and the red one (default: the
    configured ``sim.red_program``, a shipped attacker's name or an .hdsl file)."""
    from hdsl.heuristics import DEFAULT_ATTACKER

    blue = blue if blue is not None else compile()
    red = red if red is not None else attacker(cfg.sim.red_program or DEFAULT_ATTACKER)
    return blue, red


def launch(coordinator: str | None = None, num_processes: int | None = None, process_id: int | None = None, *,
           connect_timeout: int | None = None, peer_timeout: int | None = None) -> bool:
    """Join a multi-process launch (``jax.distributed``), as ``hdslc run --coordinator
    HOST:PORT --num-processes N --process-id I`` does; missing values come from srun or
    mpirun. Call it first, before anything starts JAX (after ``use_cpu_cores`` on a CPU),
    in every process with the same program. ``evolve`` and ``run`` then spread their
    work over every process's devices, process 0 alone writes the run directory (a
    shared filesystem), and every process returns the same results. Returns False
    when there is nothing to join (one process). Raises ``DistributedError`` (a
    ``UserError``) for a bad value or when not every process connects within
    ``connect_timeout`` s. A process that stops answering for ``peer_timeout`` s ends
    the others (message on stderr, exit code 4). Call ``leave()`` at the end."""
    from hdsl.runtime import distributed

    found = distributed.resolve(coordinator, num_processes, process_id, connect_timeout=connect_timeout,
                                peer_timeout=peer_timeout)
    distributed.start(found)
    return found is not None


def leave() -> None:
    """Leave the launch ``launch()`` joined, in order (process 0, which hosts the
    coordination service, last); nothing to do for a single process."""
    from hdsl.runtime import distributed

    distributed.finish()


def _open(cfg: RunConfig, out: Path, blue: HeuristicTable, red: HeuristicTable) -> None:
    from hdsl.runtime.storage import open_run_shared

    manifest = {"table": blue.hash, "attacker": red.hash, "stage1_config": cfg.digest("seed", "sim", "ga", "stage1")}
    open_run_shared(out, manifest, cfg.to_dict())


def evolve(cfg: RunConfig, out: PathLike, *, blue: HeuristicTable | None = None, red: HeuristicTable | None = None,
           cells: Sequence[tuple[int, int]] | None = None, progress: Progress | None = None) -> dict:
    """Stage 1 (what ``hdslc evolve`` runs): the GA on every (reds, blues) cell of
    ``cfg.stage1`` (or only ``cells``), resumable in the run directory ``out``.
    Returns ``{"results": {(r, b): ...}, "ptable": {"p": ...}, "summary": ...}``;
    ``progress(event, **info)`` sees "cell", "generation" and "cell_done" events, and
    "warning" (``message``; without ``progress``, a Python warning) when a finished
    cell's missing or corrupt library is recomputed from its GA checkpoint.
    ``blue`` defaults to the shipped library, ``red`` to the configured attacker."""
    from hdsl.runtime.stage1 import run_stage1

    blue, red = _tables(cfg, blue, red)
    if cells is not None:
        (r0, r1), (b0, b1) = cfg.stage1.reds, cfg.stage1.blues
        bad = [c for c in cells if not (r0 <= c[0] <= r1 and b0 <= c[1] <= b1)]
        if bad:
            raise UserError(f"cell {bad[0]} is outside the configured grid {r0}-{r1} x {b0}-{b1} (stage1.reds, stage1.blues)")
    out = Path(out)
    _open(cfg, out, blue, red)
    return run_stage1(cfg, blue, red, out, progress=progress, only_cells=list(cells) if cells is not None else None)


def allocate(p: Any, reds: int, blues: int, *, k: int | None = None, b_max: int | None = None, top: int = 1,
             use_all: bool = True) -> list[Allocation]:
    """Stage 2 (what ``hdslc dp`` runs): the ``top`` best splits of ``reds``
    attackers into groups of at most ``k``, each with its own defenders, maximising
    the product of ``p[r-1][b-1]`` (a win-rate table, rows reds, columns blues).
    ``use_all``: exactly ``blues`` defenders (else at most). A NaN cell was never
    measured and is left out. Raises ``InfeasibleError`` (also when only unmeasured
    cells could serve the request), ``TableError`` or ``ArgumentError`` (all ``UserError``)."""
    from hdsl.runtime import dp

    return dp.solve(p, reds, blues, k=k, b_max=b_max, top=top, use_all=use_all)


def load_ptable(path: PathLike) -> Any:
    """A win-rate table from a JSON file or a run directory (``stage1/ptable.json``),
    as ``hdslc dp --table`` reads it: an (R, B) array, NaN in every cell that was
    never measured (0 episodes), which ``allocate`` leaves out."""
    from hdsl.runtime import dp

    return dp.load_table(path)[0]


def run(cfg: RunConfig, out: PathLike, *, blue: HeuristicTable | None = None, red: HeuristicTable | None = None,
        progress: Progress | None = None) -> dict:
    """The GA-DP pipeline (what ``hdslc run`` computes, without the HTML report):
    Stage 1 (reused when finished in ``out``), then for every scenario of
    ``cfg.pipeline`` Stages 2-4 and the baselines. Returns ``{(reds, ratio): result}``
    with ``result["methods"][name]`` the held-out win rates of each method."""
    from hdsl.runtime import distributed
    from hdsl.runtime.pipeline import run_pipeline

    blue, red = _tables(cfg, blue, red)
    evolve(cfg, out, blue=blue, red=red, progress=progress)
    distributed.barrier("hdsl-stage1")  # in a launch: Stage 1's files are written before any process reads them
    return run_pipeline(cfg, blue, red, Path(out), progress=progress)


# ----------------------------------------------------------------- checking the compiler


def example_view(n: int = 4, m: int = 5, seed: int = 0):
    """A random, well-formed ``TeamView`` of ``n`` defenders and ``m`` attackers:
    the input a table's ``act`` takes, for experiments and tests."""
    from hdsl.compiler.certify import example_view as _view

    return _view(n, m, seed)


def reference_act(table: HeuristicTable, view, hid, igenes, fgenes, key, ekey):
    """What the NumPy reference interpreter (compiler/reference.py, sharing no code
    with the lowering) says every agent of ``view`` does: ``(kinds (N,), vecs (N, 2))``,
    to compare with ``table.act(key, ekey, view, hid, igenes, fgenes)``."""
    from hdsl.compiler.reference import run_table

    return run_table(table.programs, view, hid, igenes, fgenes, key, ekey)


def certify(table: HeuristicTable) -> list:
    """The branch-free certificate of every program and of the dispatch
    (``hdslc compile --certify``): a list of ``Certificate`` with ``ok`` and the
    primitives found."""
    from hdsl.compiler.certify import certify as _certify

    return _certify(table)


# ----------------------------------------------------------------- the LLM tooling


def prompt(task: str | None = None, n: int = 5) -> str:
    """The self-contained prompt ``hdslc llm prompt`` prints: the scenario, the
    language reference generated from the checker's own tables, examples, and the
    task (``task`` adds to the standing instructions; ``n`` heuristics asked for)."""
    from hdsl.llm.prompt import build_prompt

    return build_prompt(task, n)


def ingest(text: str, out_dir: PathLike | None = None, *, source: str = "<api>") -> list[IngestOutcome]:
    """Extract every candidate from a model's response, check it, screen out
    duplicates of the library and of ``out_dir``, and (with ``out_dir``) write
    each accepted program there with a provenance header. Returns one outcome
    per candidate: ``status`` accepted / rejected / duplicate / ignored."""
    from hdsl.llm.ingest import Ingester, Provenance

    ing = Ingester(None if out_dir is None else Path(out_dir), Provenance(source))
    return ing.ingest_text(text, source)


def generate(base_url: str, model: str, out_dir: PathLike, *, api_key: str | None = None, task: str | None = None,
             n: int = 5, max_repairs: int = 2, timeout: float = 120.0) -> GenerateReport:
    """Ask an OpenAI-compatible endpoint for heuristics, ingest the answer into
    ``out_dir`` and send each rejected candidate back with its diagnostics, up to
    ``max_repairs`` times (what ``hdslc llm generate`` does). Request failures
    land in ``report.errors``; nothing the model writes is run as Python."""
    from hdsl.llm.client import ChatClient, RetryPolicy
    from hdsl.llm.generate import generate as _generate
    from hdsl.llm.ingest import Ingester, Provenance

    try:
        client = ChatClient(base_url, model, api_key, timeout=timeout, retry=RetryPolicy(retries=1, base_delay=0.5))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    ing = Ingester(Path(out_dir), Provenance(f"{base_url} conversation", model))
    return _generate(client, ing, prompt(task, n), n=n, max_repairs=max_repairs, source=f"{base_url} conversation")


def _dotted(settings: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"screen": {"population": 16}} and {"screen.population": 16} alike -> {"screen.population": 16}."""
    out: dict[str, Any] = {}
    for k, v in settings.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_dotted(v, key + "."))
        else:
            out[key] = v
    return out


def evolve_library(out: PathLike, model: str | None = None, *, base_url: str | None = None,
                   settings: EvolveSettings | Mapping[str, Any] | None = None, config: PathLike | None = None,
                   api_key: str | None = None, progress: Progress | None = None) -> EvolveResult:
    """Grow the library with a language model and keep only what helps (what
    ``hdslc llm evolve`` runs; docs/llm.md): round after round, a prompt built from
    the library's scoreboard, new heuristics from the OpenAI-compatible endpoint at
    ``base_url`` (ingested and repaired as ``generate`` does), each screened by its
    marginal value to the library (``hdsl.runtime.marginal.marginal_screen``), the
    helpful ones kept in ``out/library/``. ``out`` is a resumable run folder: run
    again to resume, a stored reply is never asked again. ``settings``: an
    ``EvolveSettings``, or a mapping over ``config`` (a TOML file), nested
    (``{"screen": {"population": 16}}``) or dotted (``{"screen.population": 16}``),
    e.g. ``rounds``, ``candidates``, ``max_repairs``, ``max_requests`` (a hard cap on
    HTTP requests), ``base`` (``"shipped"``, shipped names or folders). Call
    ``use_cpu_cores()`` and ``use_compile_cache()`` first, as ``hdslc`` does. Returns an
    ``EvolveResult`` (``kept``, ``rejected`` with reasons, ``rounds``, ``requests``,
    ``report``: the page ``out/index.html``). Raises ``UserError`` (``ConfigError``,
    ``StorageError``) for bad settings or a run folder made otherwise; never for
    what a model or a server sends."""
    from hdsl.llm.evolve import EvolveSettings, evolve_library as _evolve, load_settings

    if isinstance(settings, EvolveSettings):
        if config is not None:
            raise UserError("evolve_library: give settings as an EvolveSettings or a config file with a mapping, not both")
        data = settings.to_dict()
        if model is not None:
            data["model"] = model
        if base_url is not None:
            data["endpoint"]["base_url"] = base_url
        resolved = load_settings(None, _dotted(data))
    elif settings is None or isinstance(settings, Mapping):
        over = _dotted(settings or {})
        if model is not None:
            over["model"] = model
        if base_url is not None:
            over["endpoint.base_url"] = base_url
        resolved = load_settings(config, over)
    else:
        raise UserError(f"settings must be an EvolveSettings or a mapping, got {type(settings).__name__}")
    return _evolve(resolved, out, api_key=api_key, progress=progress)


# The classes and exceptions the docstrings name, from the modules that define them;
# imported on first use (``hdsl.TeamError``), so ``import hdsl`` stays cheap.
_LAZY = {
    "HeuristicTable": "hdsl.compiler.table", "Chromosome": "hdsl.runtime.chromosome", "SimConfig": "hdsl.runtime.config",
    "Cause": "hdsl.runtime.sim", "Allocation": "hdsl.runtime.dp", "TeamView": "hdsl.compiler.prelude",
    "Certificate": "hdsl.compiler.certify",
    "DiagnosticError": "hdsl.dsl.diagnostics", "TeamError": "hdsl.runtime.teams", "ConfigError": "hdsl.runtime.config",
    "TableError": "hdsl.runtime.dp", "InfeasibleError": "hdsl.runtime.dp", "ArgumentError": "hdsl.runtime.dp",
    "StorageError": "hdsl.runtime.storage", "DistributedError": "hdsl.runtime.distributed",
    "EvolveSettings": "hdsl.llm.evolve", "EvolveResult": "hdsl.llm.evolve",
    "MarginalSettings": "hdsl.runtime.marginal", "MarginalResult": "hdsl.runtime.marginal",
    "CandidateLift": "hdsl.runtime.marginal", "MarginalError": "hdsl.runtime.marginal",
}


def __getattr__(name: str) -> Any:
    """``hdsl.api.TeamError`` and the other names of ``_LAZY``: imported when first asked for."""
    if name in _LAZY:
        import importlib

        obj = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = obj
        return obj
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# In the order of a study (docs/api.md follows it).
__all__ = [
    "load", "check", "compile", "attacker", "source", "certify", "example_view", "reference_act",
    "config", "use_cpu_cores", "use_compile_cache", "launch", "leave", "team", "simulate", "difficulty", "render", "evolve", "allocate", "load_ptable", "run",
    "prompt", "ingest", "generate", "marginal_screen", "evolve_library",
    "Library", "Simulation", "Rendering", "HdslError", "UserError", "InternalError", *_LAZY,
]
