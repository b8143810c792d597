"""The paper's Tables 1-3 as experiment specifications, beside the paper's numbers.

Every model is trained in Square-World without pedestrians, as in the paper; a table is a list
of rows, each an evaluation setting (world, pedestrians) of one trained configuration
(method, K) over seeds. A run needed by several rows or tables (bevnav with the default K = 3
is Table 1's BEVNav rows, Table 2's and Table 3's K = 3 row) is trained once.

The paper's numbers come from ``bevnav/data/paper_tables.toml`` (a copy of
``shared/reference/paper_tables.toml``). The tables also carry rows the paper lacks
(:data:`BEYOND_PAPER`, their paper cells empty): the BEV baselines in Lobby-World, drq-b (the BEV
encoder with shifted critic views) in both worlds, and Table 3's K = 0..3 in Lobby-World's crowds.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from importlib import resources

from bevnav.errors import BevnavError

METRICS = ("sr", "velocity", "spl", "reward")
DEFAULT_K = 3  # bevnav's temporal window; Table 3's K = 3 row is the plain bevnav run


@dataclass(frozen=True)
class RunSpec:
    """One training run: ``method`` with seed ``seed``; ``k`` overrides the temporal window
    (Table 3), ``None`` keeps the method's default."""

    method: str
    seed: int
    k: int | None = None

    @property
    def name(self) -> str:
        """Run directory name, e.g. ``bevnav-s0`` or ``bevnav-k1-s2``."""
        return f"{self.method}{'' if self.k is None else f'-k{self.k}'}-s{self.seed}"

    def sort_key(self) -> tuple:
        """Seed first: a reproduce cut short has one seed of every configuration before a
        second seed of any (Ray starts the trainings in this order)."""
        return (self.seed, self.method, -1 if self.k is None else self.k)

    def method_key(self) -> tuple:
        """Method first, for reports: a method's seeds side by side."""
        return (self.method, -1 if self.k is None else self.k, self.seed)


@dataclass(frozen=True)
class Row:
    """One row of a table: configuration (method, K) evaluated at (world, pedestrians)."""

    method: str
    world: str
    pedestrians: int
    paper: dict  # the paper's sr, velocity, spl, reward; empty for a row beyond the paper
    k: int | None = None

    @property
    def in_paper(self) -> bool:
        return bool(self.paper)

    def run(self, seed: int) -> RunSpec:
        return RunSpec(self.method, seed, self.k)

    @property
    def setting(self) -> str:
        """The evaluation's file stem, e.g. ``lobby-p10``."""
        return f"{self.world}-p{self.pedestrians}"


CROWDS = (5, 10, 15, 20)  # Table 2's pedestrian counts

#: Rows beyond the paper's tables, ours (empty paper cells), each table's after its own. The paper
#: gives sac-b and curl-b only in Square-World, so whether BEVNav's auxiliary losses help where
#: the world and the crowds are new (its claim for Lobby-World) has no same-encoder baseline
#: there; and it ablates the temporal window K only in Square-World, where nothing moves. These
#: rows' runs are the tables' own, so they cost evaluations only (paired with bevnav on the same
#: episodes like any row); Table 3's K = 3 crowd rows are Table 2's bevnav evaluations.
#: drq-b (the BEV encoder with DrQ's shifted critic views, no auxiliary loss) is the one
#: configuration with runs of its own: bevnav's critic also trains on a shifted view (SCL's
#: first view), so drq-b tells the gain of the augmentation from that of the contrastive losses.
BEYOND_PAPER_METHODS = ("sac-b", "drq-b", "curl-b")
BEYOND_PAPER = {
    "table1": [Row("drq-b", "square", 0, {})] + [Row(m, "lobby", 0, {}) for m in BEYOND_PAPER_METHODS],
    "table2": [Row(m, "lobby", n, {}) for n in CROWDS for m in BEYOND_PAPER_METHODS],
    "table3": [Row("bevnav", "lobby", n, {}, None if k == DEFAULT_K else k) for n in CROWDS for k in range(4)],
}


@dataclass(frozen=True)
class Table:
    name: str
    title: str
    rows: list[Row] = field(default_factory=list)

    def runs(self, seeds: int) -> list[RunSpec]:
        """The training runs the table needs, each once, sorted."""
        return sorted({row.run(s) for row in self.rows for s in range(seeds)}, key=RunSpec.sort_key)

    def evaluations(self, seeds: int) -> list[tuple[RunSpec, str, int]]:
        """(run, world, pedestrians) for every evaluation the table needs, each once."""
        return sorted({(row.run(s), row.world, row.pedestrians) for row in self.rows for s in range(seeds)},
                      key=lambda e: (e[0].sort_key(), e[1], e[2]))


def _paper_rows(name: str) -> list[dict]:
    text = resources.files("bevnav.data").joinpath("paper_tables.toml").read_text()
    return tomllib.loads(text)[name]["rows"]


def _paper(r: dict) -> dict:
    return {m: r[m] for m in METRICS}


def _with_beyond_paper(name: str, rows: list[Row]) -> list[Row]:
    """``rows`` with the table's :data:`BEYOND_PAPER` rows, each after the last row of its setting."""
    rows = list(rows)
    for extra in BEYOND_PAPER.get(name, []):
        same = [i for i, r in enumerate(rows) if (r.world, r.pedestrians) == (extra.world, extra.pedestrians)]
        rows.insert(same[-1] + 1 if same else len(rows), extra)
    return rows


def load_tables() -> dict[str, Table]:
    """The three tables of the paper: Table 1 (no pedestrians, Square and Lobby), Table 2
    (Lobby with 5-20 pedestrians) and Table 3 (bevnav's window K = 0..3, Square), each with its
    :data:`BEYOND_PAPER` rows."""
    t1 = Table("table1", "Results without pedestrians (paper Table 1)", _with_beyond_paper(
        "table1", [Row(r["method"], r["world"], 0, _paper(r)) for r in _paper_rows("table1")]))
    t2 = Table("table2", "Lobby-World with pedestrians, trained in Square-World (paper Table 2)", _with_beyond_paper(
        "table2", [Row(r["method"], "lobby", int(r["pedestrians"]), _paper(r)) for r in _paper_rows("table2")]))
    t3 = Table("table3", "Ablation of the prediction window K, Square-World (paper Table 3) and Lobby-World's crowds",
               _with_beyond_paper("table3", [Row("bevnav", "square", 0, _paper(r),
                                                 None if int(r["k"]) == DEFAULT_K else int(r["k"]))
                                             for r in _paper_rows("table3")]))
    return {t.name: t for t in (t1, t2, t3)}


def _pick(tables: dict[str, Table], name: str) -> Table:
    if name not in tables:
        raise BevnavError(f"table: unknown table {name!r} (choose from {', '.join(tables)})")
    return tables[name]


def get_table(name: str) -> Table:
    return _pick(load_tables(), name)


def select_tables(names: str) -> list[Table]:
    """``"table1"``, a comma-separated list (``"table1,table3"``) or ``"all"``: the tables, in
    the paper's order, each once."""
    tables = load_tables()  # the paper's data, read once
    if names.strip() == "all":
        return list(tables.values())
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    if not wanted:
        raise BevnavError(f"table: expected table1, table2, table3, a comma-separated list or all, got {names!r}")
    chosen = {_pick(tables, n).name for n in wanted}
    return [t for n, t in tables.items() if n in chosen]


def merge_tables(tables: list[Table]) -> Table:
    """One table with every row of ``tables``: its runs and evaluations are the union, each once
    (bevnav's K = 3 runs serve Tables 1, 2 and 3), so one plan trains them all."""
    if len(tables) == 1:
        return tables[0]
    return Table("+".join(t.name for t in tables), "; ".join(t.title for t in tables),
                 [row for t in tables for row in t.rows])
