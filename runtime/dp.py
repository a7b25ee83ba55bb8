"""Stage 2: the exact dynamic-programming allocation of defenders to attacker groups.

Stage 1 leaves a win-rate table ``P(r, b)``: the probability that ``b`` blue
defenders beat ``r`` red attackers, for ``r = 1..k`` (rows) and ``b = 1..b_max``
(columns). Stage 2 splits ``R`` attackers into groups of at most ``k``, gives each
group at least one of the ``B`` defenders, and maximises the joint win rate

    V = prod_i P(r_i, b_i)

(the paper's eq. 1: groups are engaged independently, so the team wins only if
every sub-team wins). An allocation is a *multiset* of ``(reds, blues)`` groups.

The recurrence
--------------
The paper's Algorithm 1 enumerates partitions of ``R`` inside a memoised
recursion and states ``O(R^3 B^3)``. The exact recurrence is much cheaper::

    f(0, 0)   = 1
    f(0, B')  = invalid                                     for B' > 0
    f(R', B') = max over 1 <= r <= min(k, R'), 1 <= b <= min(b_max, B')
                of P(r, b) * f(R' - r, B' - b)

Every state ``(R', B')`` looks at ``k * b_max`` predecessors, so the whole
table costs ``O(R * B * k * b_max)`` transitions (``operation_count``).
``f(0, B' > 0)`` is invalid because by default every defender is used
("exactly B", as in the paper); ``use_all=False`` instead takes the best over
all ``B' <= B``, leaving the rest idle.

Canonical order, and why every multiset appears once
----------------------------------------------------
The max above is over *sequences* of groups: ``(3,4) + (2,3)`` and
``(2,3) + (3,4)`` are the same allocation reached twice. For the single best
value that is harmless, but the top-M list must not hold the same multiset twice.
So the item types -- the ``k * b_max`` possible groups ``(r, b)`` -- are put in
one fixed order (lexicographic in ``(r, b)``), and the table is filled as an
unbounded knapsack over the types, one type at a time::

    F_t(R', B') = F_{t-1}(R', B')  U  { S + (r_t, b_t) : S in F_t(R' - r_t, B' - b_t) }

``F_t`` holds the allocations that use only types ``<= t``. The two sides of the
union are disjoint (the left has no group of type ``t``, the right has at least
one), and by induction each side holds every multiset once, so ``F_t`` does too:
a multiset is built in exactly one way, by adding its groups in non-decreasing
type order. Read backwards, that is the canonical order of an ``Allocation``:
groups sorted descending. No deduplication is needed.

Top-M is exact: adding a group multiplies every candidate by the same
``P(r_t, b_t)``, which preserves their order, so the M best of a union of two
disjoint lists are among the M best of each. Each state keeps its M best partial
solutions, and a merge is a sort of ``2M`` candidates.

Numerics
--------
Products of many win rates underflow (``0.1 ** 400 == 0.0``), so the DP works in
log space; ``Allocation.log_value`` keeps the exact ranking key, ``value`` the
product. A cell that is exactly 0 has log ``-inf`` and still yields a (worthless)
allocation; an empty slot is ``NaN``, which sorts after ``-inf``. Use ``smooth``
on Stage 1 counts, ``(wins + 1) / (episodes + 2)``, so no cell is exactly 0.

Unmeasured cells
----------------
A cell ``P(r, b)`` that is ``NaN`` (``null`` in a JSON table; any cell measured
over 0 episodes) was never measured: it is left out of the DP, as if its group
type did not exist. Smoothing would otherwise invent a rate for it,
``(0 + 1) / (0 + 2) = 0.5``. ``unmeasured`` lists such cells; a request that
only they could serve is an ``InfeasibleError`` that says so.

Ties are broken deterministically: between equal values the allocation found
with earlier (smaller) group types wins, and with ``use_all=False`` the one
using fewer defenders.

This module is pure NumPy and never imports jax, so the CLI stays fast.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from hdsl.dsl.errors import UserError

__all__ = [
    "Allocation",
    "ArgumentError",
    "InfeasibleError",
    "TableError",
    "check_table",
    "fewest_blues",
    "load_table",
    "operation_count",
    "paper_bound",
    "smooth",
    "unmeasured",
    "solve",
    "validate",
    "value_curve",
]

#: Where a Stage 1 run directory keeps its win-rate table.
PTABLE_RELPATH = Path("stage1") / "ptable.json"


class TableError(UserError, ValueError):
    """A win-rate table (file or array) is malformed: shape, values, JSON."""


class InfeasibleError(UserError, ValueError):
    """No allocation exists for these numbers of attackers and defenders."""


class ArgumentError(UserError, ValueError):
    """An argument out of range: k, b_max, top, a target rate, a group of an allocation."""


# --------------------------------------------------------------------------- #
# Allocation
# --------------------------------------------------------------------------- #


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


@dataclass(frozen=True)
class Allocation:
    """A multiset of attacker groups, each engaged by its own defender sub-team.

    ``groups`` holds ``(reds, blues)`` pairs in canonical order (sorted
    descending), so two allocations are equal exactly when they are the same
    multiset; the constructor sorts whatever order it is given. ``value`` is the
    joint win rate ``prod P(r_i, b_i)``; ``log_value`` is its logarithm, kept
    separately because ``value`` underflows to 0.0 for large teams while the log
    still ranks them (it defaults to ``log(value)``).
    """

    groups: tuple[tuple[int, int], ...]
    value: float
    log_value: float = field(default=None, compare=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        groups = []
        for g in self.groups:
            if len(g) != 2:
                raise ArgumentError(f"a group is a (reds, blues) pair, got {g!r}")
            r, b = (int(x) for x in g)
            if r < 1 or b < 1:
                raise ArgumentError(f"a group needs at least 1 red and 1 blue, got ({r}, {b})")
            groups.append((r, b))
        object.__setattr__(self, "groups", tuple(sorted(groups, reverse=True)))
        object.__setattr__(self, "value", float(self.value))
        if self.log_value is None:
            log_value = math.log(self.value) if self.value > 0 else -math.inf
            object.__setattr__(self, "log_value", log_value)
        else:
            object.__setattr__(self, "log_value", float(self.log_value))

    @property
    def reds(self) -> int:
        """Total attackers covered."""
        return sum(r for r, _ in self.groups)

    @property
    def blues(self) -> int:
        """Total defenders used."""
        return sum(b for _, b in self.groups)

    def describe(self, compact: bool = False) -> str:
        """Human form, e.g. ``3R×4B + 2R×3B``; ``compact`` writes repeats as ``10×(5R×8B)``."""
        if not compact:
            return " + ".join(f"{r}R×{b}B" for r, b in self.groups) or "(empty)"
        runs: list[list[Any]] = []
        for g in self.groups:
            if runs and runs[-1][0] == g:
                runs[-1][1] += 1
            else:
                runs.append([g, 1])
        return " + ".join(
            f"{r}R×{b}B" if n == 1 else f"{n}×({r}R×{b}B)" for (r, b), n in runs
        ) or "(empty)"

    def to_json(self) -> dict[str, Any]:
        """``{"value": V, "groups": [[r, b], ...]}``."""
        return {"value": self.value, "groups": [[r, b] for r, b in self.groups]}


# --------------------------------------------------------------------------- #
# Tables
# --------------------------------------------------------------------------- #


def check_table(p: Any, source: str = "table", *, missing: str | None = None) -> np.ndarray:
    """Return ``p`` as a validated float64 array of shape ``(k, b_max)``.

    ``p[i, j]`` is the win rate of ``j+1`` blues against ``i+1`` reds. Raises
    ``TableError`` (naming ``source``) unless the table is a non-empty,
    rectangular 2-D array of finite numbers in ``[0, 1]``. With ``missing``,
    unmeasured cells are allowed and come back as NaN: ``"null"`` accepts None
    (JSON null), ``"nan"`` None and NaN too; at least one cell must be measured.
    """
    out = _to_matrix(p, source, "p", lo=0.0, hi=1.0, missing=missing)
    if missing and np.isnan(out).all():
        raise TableError(f"{source}: no cell was measured (every cell is unmeasured), so no allocation can be scored")
    return out


def unmeasured(p: Any, k: int | None = None, b_max: int | None = None) -> list[tuple[int, int]]:
    """The cells ``(reds, blues)`` of a table that were never measured (NaN), within
    ``k`` rows and ``b_max`` columns (default: all): the DP leaves them out."""
    p = check_table(p, missing="nan")
    rows, cols = p.shape
    k = rows if k is None else min(k, rows)
    b_max = cols if b_max is None else min(b_max, cols)
    return [(int(i) + 1, int(j) + 1) for i, j in np.argwhere(np.isnan(p[:k, :b_max]))]


def mask_unmeasured(p: Any, measured: Any) -> np.ndarray:
    """``p`` as float64 with NaN (unmeasured: left out of the DP) wherever ``measured`` is false."""
    return np.where(np.asarray(measured, bool), np.asarray(p, np.float64), np.nan)


def _to_matrix(obj: Any, source: str, name: str, *, lo: float, hi: float | None,
               missing: str | None = None) -> np.ndarray:
    """Validate a nested list / array of numbers and return it as float64 2-D."""
    label = f"{source}: " if name == "p" else f"{source}: '{name}' "
    if isinstance(obj, np.ndarray):
        if obj.ndim != 2:
            raise TableError(f"{label}must be 2-D (rows = reds, columns = blues), got shape {obj.shape}")
        if obj.dtype == bool or not np.issubdtype(obj.dtype, np.number):
            raise TableError(f"{label}must hold numbers, got dtype {obj.dtype}")
        rows = obj.tolist()
    else:
        if not isinstance(obj, (list, tuple)):
            raise TableError(f"{label}must be a list of rows, got {type(obj).__name__}")
        rows = list(obj)
    if not rows:
        raise TableError(f"{label}is empty: it needs at least one row (1 red)")
    width = None
    for i, row in enumerate(rows, start=1):
        if not isinstance(row, (list, tuple)):
            raise TableError(f"{label}row {i} must be a list of numbers, got {type(row).__name__}")
        if width is None:
            width = len(row)
            if width == 0:
                raise TableError(f"{label}row 1 is empty: it needs at least one column (1 blue)")
        elif len(row) != width:
            raise TableError(f"{label}row {i} has {len(row)} entries, expected {width}")
        for j, x in enumerate(row, start=1):
            where = f"{label}row {i}, column {j} ({_plural(i, 'red')} vs {_plural(j, 'blue')})"
            if missing and (x is None or (missing == "nan" and isinstance(x, float) and math.isnan(x))):
                continue
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                raise TableError(f"{where} is {x!r}, not a number")
            if not math.isfinite(x):
                raise TableError(f"{where} is {x}, not a finite number")
            if x < lo or (hi is not None and x > hi):
                bounds = f"[{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
                raise TableError(f"{where} is {x}, outside {bounds}")
    return np.array([[math.nan if x is None else x for x in row] for row in rows], dtype=np.float64)


def smooth(wins: Any, episodes: Any = None) -> np.ndarray:
    """Laplace-smoothed win rates ``(wins + 1) / (episodes + 2)``: no cell is exactly 0 or 1.
    A cell of 0 episodes was never measured: NaN, which the DP leaves out.

    ``episodes`` is an array of the same shape as ``wins`` or one number for
    every cell. With ``episodes=None``, ``wins`` is taken to be a plain win-rate
    table already and is returned validated (as float64), unchanged.
    """
    if episodes is None:
        return check_table(wins)
    w = _to_matrix(wins, "wins", "wins", lo=0.0, hi=None)
    if np.ndim(episodes) == 0:
        if isinstance(episodes, bool) or not math.isfinite(float(episodes)) or float(episodes) < 0:
            raise TableError(f"episodes must be a finite number >= 0, got {episodes!r}")
        n = np.full_like(w, float(episodes))
    else:
        n = _to_matrix(episodes, "episodes", "episodes", lo=0.0, hi=None)
        if n.shape != w.shape:
            raise TableError(f"wins has shape {w.shape} but episodes has shape {n.shape}")
    bad = np.argwhere(w > n)
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise TableError(
            f"row {i + 1}, column {j + 1}: {w[i, j]:g} wins out of only {n[i, j]:g} episodes"
        )
    return np.where(n > 0, (w + 1.0) / (n + 2.0), np.nan)


def load_table(path: str | Path) -> tuple[np.ndarray, dict[str, Any]]:
    """Read a win-rate table from a JSON file or a Stage 1 run directory.

    The file is ``{"p": [[...], ...]}`` where ``p[i][j]`` is the win rate of
    ``i+1`` reds against ``j+1`` blues. If it also has ``"wins"`` and
    ``"episodes"`` (arrays of the same shape, or one episode count for every
    cell), the smoothed rates ``(wins+1)/(episodes+2)`` are used instead of
    ``p``. A directory is read as a Stage 1 run: ``<dir>/stage1/ptable.json``.
    A cell of 0 episodes, or ``null`` in ``p``, was never measured: it comes
    back NaN and the DP leaves it out.

    Returns ``(p, meta)``: ``meta`` holds the file's other top-level keys, plus
    ``"path"`` (the file read), ``"smoothed"`` (whether counts were used) and
    ``"unmeasured"`` (the cells left out, as ``[reds, blues]`` pairs).
    Every problem raises ``TableError`` naming the file.
    """
    path = Path(path)
    if path.is_dir():
        file = path / PTABLE_RELPATH
        if not file.is_file():
            raise TableError(
                f"{path}: is a directory but has no {PTABLE_RELPATH.as_posix()} "
                "(pass a table file, or a run directory whose Stage 1 has finished)"
            )
    else:
        file = path
    src = str(file)
    try:
        text = file.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TableError(f"{src}: no such file") from None
    except UnicodeDecodeError as exc:
        kind = _binary_kind(file)
        raise TableError(
            f"{src}: {kind or 'not UTF-8 text (' + exc.reason + f' at byte {exc.start})'}; expected a JSON win-rate "
            f"table {{\"p\": [[...], ...]}} or a run folder (with {PTABLE_RELPATH.as_posix()})") from None
    except OSError as exc:
        raise TableError(f"{src}: cannot read: {exc.strerror or exc}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TableError(f"{src}:{exc.lineno}:{exc.colno}: invalid JSON: {exc.msg}") from None
    if not isinstance(doc, dict):
        raise TableError(f"{src}: expected a JSON object with a \"p\" key, got a JSON {_json_kind(doc)}")

    has_counts = "wins" in doc or "episodes" in doc
    if has_counts:
        if "wins" not in doc or "episodes" not in doc:
            have, missing = ("wins", "episodes") if "wins" in doc else ("episodes", "wins")
            raise TableError(f"{src}: has '{have}' but no '{missing}'; smoothing needs both")
        wins = _to_matrix(doc["wins"], src, "wins", lo=0.0, hi=None)
        episodes = doc["episodes"]
        if isinstance(episodes, list):
            episodes = _to_matrix(episodes, src, "episodes", lo=0.0, hi=None)
        elif isinstance(episodes, bool) or not isinstance(episodes, (int, float)):
            raise TableError(f"{src}: 'episodes' must be a number or a list of rows, got {_json_kind(episodes)}")
        try:
            p = smooth(wins, episodes)
        except TableError as exc:
            raise TableError(f"{src}: {exc}") from None
        if np.isnan(p).all():
            raise TableError(f"{src}: no cell was measured (every cell has 0 episodes)")
        if "p" in doc:
            raw = check_table(doc["p"], src, missing="null")
            if raw.shape != p.shape:
                raise TableError(f"{src}: 'p' has shape {raw.shape} but 'wins' has shape {p.shape}")
    elif "p" in doc:
        p = check_table(doc["p"], src, missing="null")
    else:
        raise TableError(f"{src}: no \"p\" key (nor \"wins\" and \"episodes\"): keys are {sorted(doc)}")

    meta = {key: value for key, value in doc.items() if key not in ("p", "wins", "episodes")}
    meta["path"] = src
    meta["smoothed"] = has_counts
    meta["unmeasured"] = [list(c) for c in unmeasured(p)]
    return p, meta


def _binary_kind(file: Path) -> str | None:
    """What a binary file looks like, from its first bytes: an .npz (a zip) or None."""
    try:
        with open(file, "rb") as fh:
            head = fh.read(4)
    except OSError:
        return None
    return "a zip or .npz archive (such as a cell's library.npz), not a JSON table" if head == b"PK\x03\x04" else None


def _json_kind(obj: Any) -> str:
    return {dict: "object", list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
        type(obj), "number"
    )


# --------------------------------------------------------------------------- #
# The DP
# --------------------------------------------------------------------------- #


@dataclass
class _Arena:
    """Persistent linked lists of groups: node ``i`` adds group type ``kind[i]``
    to the partial allocation ``parent[i]``. Node 0 is the empty allocation.

    Nodes are never changed once made, so a state's slots can point at partial
    solutions of earlier states even after those states are improved.
    """

    kind: np.ndarray = field(default_factory=lambda: np.zeros(1024, dtype=np.int32))
    parent: np.ndarray = field(default_factory=lambda: np.full(1024, -1, dtype=np.int64))
    size: int = 1  # node 0 = the empty allocation

    def add(self, kind: int, parents: np.ndarray) -> np.ndarray:
        """Make one node per entry of ``parents`` (all of type ``kind``); return their ids."""
        n = parents.size
        if self.size + n > self.kind.size:
            cap = max(2 * self.kind.size, self.size + n)
            self.kind = np.resize(self.kind, cap)
            self.parent = np.resize(self.parent, cap)
        ids = np.arange(self.size, self.size + n, dtype=np.int64)
        self.kind[ids] = kind
        self.parent[ids] = parents
        self.size += n
        return ids

    def kinds_of(self, node: int) -> list[int]:
        """The group types of a partial allocation, last-added first."""
        out = []
        while node > 0:
            out.append(int(self.kind[node]))
            node = int(self.parent[node])
        return out


@dataclass
class _Tables:
    """The filled DP: ``logv[R', B', j]`` is the log value of the ``j``-th best
    allocation of ``R'`` reds to exactly ``B'`` blues (NaN: no such slot), and
    ``node[R', B', j]`` its id in ``arena`` (-1 when empty)."""

    logv: np.ndarray  # (R+1, B+1, M) float64
    node: np.ndarray  # (R+1, B+1, M) int64
    arena: _Arena
    types: list[tuple[int, int]]


def _fill(logp: np.ndarray, reds: int, blues: int, k: int, b_max: int, top: int) -> _Tables:
    """Run the top-M unbounded-knapsack DP over group types (see the module docstring)."""
    M = top
    logv = np.full((reds + 1, blues + 1, M), np.nan)
    node = np.full((reds + 1, blues + 1, M), -1, dtype=np.int64)
    logv[0, 0, 0] = 0.0  # f(0, 0) = 1: the empty allocation, node 0
    node[0, 0, 0] = 0
    arena = _Arena()
    types = [(r, b) for r in range(1, min(k, reds) + 1) for b in range(1, min(b_max, blues) + 1)]
    for t, (r, b) in enumerate(types):
        lp = logp[r - 1, b - 1]
        if np.isnan(lp):  # never measured: left out of the DP
            continue
        width = blues + 1 - b  # states B' = b..blues take predecessors B' - b = 0..blues - b
        # Rows R0..R0+r-1 read rows R0-r..R0-1 only, which are final for types <= t,
        # so a block of r rows is updated at once.
        for R0 in range(r, reds + 1, r):
            R1 = min(R0 + r, reds + 1)
            cand_v = logv[R0 - r : R1 - r, :width] + lp  # (rows, width, M)
            if np.isnan(cand_v[..., 0]).all():  # slots fill in order: slot 0 empty = all empty
                continue
            cand_n = node[R0 - r : R1 - r, :width]
            cur_v = logv[R0:R1, b:]  # views: written in place
            cur_n = node[R0:R1, b:]
            if M == 1:
                c, o = cand_v[..., 0], cur_v[..., 0]
                better = (c > o) | (np.isnan(o) & ~np.isnan(c))  # ties keep the earlier types
                if better.any():
                    o[better] = c[better]
                    cur_n[..., 0][better] = arena.add(t, cand_n[..., 0][better])
                continue
            merged_v = np.concatenate([cur_v, cand_v], axis=-1)  # (rows, width, 2M)
            merged_n = np.concatenate([cur_n, cand_n], axis=-1)
            # Ascending sort of -value: best first, -inf (zero product) next, NaN (empty) last.
            # Stable, so on ties the existing allocation (earlier types) stays ahead.
            n = merged_v.shape[0] * merged_v.shape[1]
            order = np.argsort(-merged_v.reshape(n, 2 * M), axis=1, kind="stable")[:, :M]
            pick = (order + 2 * M * np.arange(n)[:, None]).ravel()  # flat index of each kept slot
            new_v = merged_v.ravel()[pick].reshape(cur_v.shape)
            new_n = merged_n.ravel()[pick].reshape(cur_n.shape)
            # A kept candidate's node id is its parent's: make the extended node.
            from_cand = (order.reshape(cur_v.shape) >= M) & ~np.isnan(new_v)
            if from_cand.any():
                new_n[from_cand] = arena.add(t, new_n[from_cand])
            cur_v[...] = new_v
            cur_n[...] = new_n
    return _Tables(logv=logv, node=node, arena=arena, types=types)


def _resolve_sizes(p: np.ndarray, k: int | None, b_max: int | None) -> tuple[int, int]:
    """Resolve ``k`` and ``b_max`` (default: the table's rows and columns) and check them."""
    rows, cols = p.shape
    out = []
    for name, value, limit, what in (("k", k, rows, "rows (reds"), ("b_max", b_max, cols, "columns (blues")):
        value = limit if value is None else _check_int(name, value)
        if value < 1:
            raise ArgumentError(f"{name} must be at least 1, got {value}")
        if value > limit:
            raise ArgumentError(f"{name}={value} but the table only has {limit} {what} 1..{limit})")
        out.append(value)
    return out[0], out[1]


def _check_feasible(reds: int, blues: int, k: int, b_max: int, use_all: bool) -> None:
    if reds < 1:
        raise InfeasibleError(f"need at least 1 attacker to allocate, got {reds}")
    need = -(-reds // k)  # ceil(R / k) groups, each needs a defender
    if blues < need:
        have = "no defender is available" if blues < 1 else (
            "only 1 defender is available" if blues == 1 else f"only {blues} defenders are available"
        )
        raise InfeasibleError(
            f"{_plural(reds, 'attacker')} need{'s' if reds == 1 else ''} at least "
            f"{_plural(need, 'group')} of at most {k}, but {have}"
        )
    if use_all and blues > reds * b_max:
        raise InfeasibleError(
            f"{blues} defenders cannot all be used: {_plural(reds, 'attacker')} form at most "
            f"{_plural(reds, 'group')} of at most {b_max} defenders ({reds * b_max} in all); "
            "leave the rest idle (use_all=False) or use fewer"
        )


#: Most DP slots ``(R+1) * (B+1) * top`` one solve may fill. Each slot costs 16
#: bytes plus, typically, a few 12-byte nodes of partial solutions: about 1 GB here.
MAX_SLOTS = 2**23


def _check_memory(reds: int, blues: int, top: int) -> None:
    slots = (reds + 1) * (blues + 1) * top
    if slots > MAX_SLOTS:
        raise ArgumentError(
            f"top={top} for {reds} attackers and {blues} defenders needs {slots:,} DP slots, "
            f"more than the {MAX_SLOTS:,} allowed (about 1 GB); ask for fewer allocations"
        )


def _check_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ArgumentError(f"{name} must be an integer, got {value!r}")
    return int(value)


def _log(p: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(p)


def _allocation(p: np.ndarray, tables: _Tables, node: int, logv: float) -> Allocation:
    groups = tuple(tables.types[t] for t in tables.arena.kinds_of(node))
    value = math.prod(float(p[r - 1, b - 1]) for r, b in groups)
    return Allocation(groups=groups, value=value, log_value=logv)


def solve(
    p: Any,
    reds: int,
    blues: int,
    *,
    k: int | None = None,
    b_max: int | None = None,
    top: int = 1,
    use_all: bool = True,
) -> list[Allocation]:
    """The ``top`` best allocations of ``reds`` attackers to ``blues`` defenders, best first.

    The allocations are distinct as multisets of ``(reds, blues)`` groups. Groups
    have ``1..k`` reds and ``1..b_max`` blues (defaults: the table's rows and
    columns). With ``use_all`` (the paper's setting) exactly ``blues`` defenders
    are used; otherwise at most ``blues``. Fewer than ``top`` allocations come
    back only when fewer exist.

    Unmeasured (NaN) cells are left out (``unmeasured`` lists them). Raises
    ``InfeasibleError`` when no allocation exists (saying so when only unmeasured
    cells could serve it), ``TableError`` for a malformed table and
    ``ArgumentError`` for a nonsensical ``k``, ``b_max`` or ``top``.
    """
    p = check_table(p, missing="nan")
    reds, blues, top = _check_int("reds", reds), _check_int("blues", blues), _check_int("top", top)
    if top < 1:
        raise ArgumentError(f"top must be at least 1, got {top}")
    k, b_max = _resolve_sizes(p, k, b_max)
    _check_feasible(reds, blues, k, b_max, use_all)
    cap = min(blues, reds * b_max)  # more blues than this can never all be placed
    _check_memory(reds, cap, top)
    tables = _fill(_log(p), reds, cap, k, b_max, top)
    if use_all:
        vals, nodes = tables.logv[reds, blues], tables.node[reds, blues]
    else:
        # Distinct totals give distinct multisets, so just merge B' = 1..cap (fewer blues first on ties).
        vals, nodes = tables.logv[reds, 1:].ravel(), tables.node[reds, 1:].ravel()
        order = np.argsort(-vals, kind="stable")[:top]
        vals, nodes = vals[order], nodes[order]
    found = [_allocation(p, tables, int(n), float(v)) for v, n in zip(vals, nodes) if n >= 0]
    if not found:
        _raise_unmeasured(p, reds, blues, k, b_max, use_all)
    return found


def _raise_unmeasured(p: np.ndarray, reds: int, blues: int, k: int, b_max: int, use_all: bool) -> None:
    """The InfeasibleError for a request the measured cells cannot serve (only the unmeasured ones could)."""
    left = unmeasured(p, k, b_max)
    shown = ", ".join(f"{r}R×{b}B" for r, b in left[:8]) + (f" and {len(left) - 8} more" if len(left) > 8 else "")
    measured = [(int(i) + 1, int(j) + 1) for i, j in np.argwhere(~np.isnan(p[:k, :b_max]))]
    have = ", ".join(f"{r}R×{b}B" for r, b in measured[:8]) + (" ..." if len(measured) > 8 else "")
    raise InfeasibleError(
        f"{_plural(reds, 'attacker')} and {'exactly' if use_all else 'at most'} {_plural(blues, 'defender')} could only be "
        f"served by cells that were never measured (0 episodes), which are left out: {shown}; the measured "
        f"cells are {have or 'none'}")


def value_curve(
    p: Any,
    reds: int,
    blues_range: Iterable[int],
    *,
    k: int | None = None,
    b_max: int | None = None,
    use_all: bool = True,
) -> list[tuple[int, Allocation | None]]:
    """The best allocation of ``reds`` attackers for every ``B`` in ``blues_range``.

    One DP pass up to ``max(blues_range)`` fills every ``f(reds, B)`` at once.
    Entries are ``(B, best)``, with ``best`` None where no allocation of exactly
    ``B`` defenders exists (or, with ``use_all=False``, of at most ``B``).
    This is the paper's resource trade-off: is an 11-defender team worth much
    more than a 10-defender one?
    """
    p = check_table(p, missing="nan")
    reds = _check_int("reds", reds)
    blues_list = [_check_int("blues", b) for b in blues_range]
    if not blues_list:
        return []
    k_, bm = _resolve_sizes(p, k, b_max)
    if reds < 1:
        _check_feasible(reds, 1, k_, bm, use_all)  # raises: no attackers
    cap = max(min(max(blues_list), reds * bm), 0)
    _check_memory(reds, cap, 1)
    tables = _fill(_log(p), reds, cap, k_, bm, 1)
    row_v, row_n = tables.logv[reds, :, 0], tables.node[reds, :, 0]
    best: list[Allocation | None] = [None] * (cap + 1)
    running: Allocation | None = None
    for b in range(1, cap + 1):
        here = _allocation(p, tables, int(row_n[b]), float(row_v[b])) if row_n[b] >= 0 else None
        if use_all:
            best[b] = here
        else:
            if here is not None and (running is None or here.log_value > running.log_value):
                running = here
            best[b] = running
    out: list[tuple[int, Allocation | None]] = []
    for b in blues_list:
        if b < 1:
            out.append((b, None))
        elif b <= cap:
            out.append((b, best[b]))
        else:  # more blues than reds * b_max
            out.append((b, None if use_all else best[cap]))
    return out


def fewest_blues(
    p: Any,
    reds: int,
    target_rate: float,
    *,
    k: int | None = None,
    b_max: int | None = None,
    max_blues: int | None = None,
    use_all: bool = True,
) -> int | None:
    """The smallest number of defenders whose best allocation wins at least ``target_rate``.

    Searches ``B = 1..max_blues`` (default ``reds * b_max``, beyond which more
    defenders cannot all be placed); returns None if no B reaches the target.
    """
    p = check_table(p, missing="nan")
    if isinstance(target_rate, bool) or not isinstance(target_rate, (int, float)) or not 0.0 <= target_rate <= 1.0:
        raise ArgumentError(f"target_rate must be a number in [0, 1], got {target_rate!r}")
    _, bm = _resolve_sizes(p, k, b_max)
    limit = _check_int("reds", reds) * bm if max_blues is None else _check_int("max_blues", max_blues)
    for b, best in value_curve(p, reds, range(1, limit + 1), k=k, b_max=b_max, use_all=use_all):
        if best is not None and best.value >= target_rate:
            return b
    return None


def validate(p: Any, allocation: Allocation | Sequence[tuple[int, int]]) -> float:
    """Recompute ``prod P(r_i, b_i)`` for an allocation (or a list of groups) from ``p``.

    Raises ``ValueError`` if a group lies outside the table. The stored
    ``allocation.value`` is not trusted: pass a refined table (Stage 4) to
    re-score an old allocation.
    """
    p = check_table(p, missing="nan")
    rows, cols = p.shape
    groups = allocation.groups if isinstance(allocation, Allocation) else tuple(allocation)
    if not groups:
        raise ArgumentError("an allocation needs at least one group")
    value = 1.0
    for i, group in enumerate(groups, start=1):
        if (
            not isinstance(group, (tuple, list))
            or len(group) != 2
            or not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in group)
        ):
            raise ArgumentError(f"group {i} is {group!r}, not a (reds, blues) pair of integers")
        r, b = int(group[0]), int(group[1])
        if not (1 <= r <= rows and 1 <= b <= cols):
            raise ArgumentError(
                f"group {i} ({r}R×{b}B) is outside the table, which covers "
                f"1..{rows} reds and 1..{cols} blues"
            )
        if math.isnan(p[r - 1, b - 1]):
            raise ArgumentError(f"group {i} ({r}R×{b}B) uses a cell that was never measured (0 episodes)")
        value *= float(p[r - 1, b - 1])
    return value


def operation_count(reds: int, blues: int, k: int, b_max: int) -> int:
    """Inner-loop transitions the DP makes: one per state ``(R', B')`` and group
    ``(r, b)`` that fits in it, i.e. ``sum over r <= k, b <= b_max of
    (R - r + 1)(B - b + 1)``, at most ``R * B * k * b_max``. (Top-M does M-wide
    merges per transition.)"""
    rs = sum(reds - r + 1 for r in range(1, min(k, reds) + 1))
    bs = sum(blues - b + 1 for b in range(1, min(b_max, blues) + 1))
    return rs * bs


def paper_bound(reds: int, blues: int) -> int:
    """The paper's stated worst case for Algorithm 1, ``R^3 * B^3`` (Proposition 1)."""
    return reds**3 * blues**3
