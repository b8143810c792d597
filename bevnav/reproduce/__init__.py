"""Re-running the paper's tables: specifications (:mod:`.tables`), the Ray runner that trains
and evaluates what is missing (:mod:`.runner`), the Markdown reports (:mod:`.report`) and
the summary of all three (:mod:`.summary`).

The package loads neither torch nor numba: a Ray task sets its threads first
(:data:`~bevnav.reproduce.config.WORKER_ENV`), so its modules import the trainer, the evaluator
and the simulator inside the functions that need them."""

from bevnav.reproduce.report import write_table
from bevnav.reproduce.config import ReproduceConfig, run_config
from bevnav.reproduce.runner import Plan, execute, plan
from bevnav.reproduce.summary import write_summary
from bevnav.reproduce.tables import Row, RunSpec, Table, get_table, load_tables, merge_tables, select_tables

__all__ = ["Plan", "ReproduceConfig", "Row", "RunSpec", "Table", "execute", "get_table", "load_tables", "merge_tables",
           "plan", "run_config", "select_tables", "write_summary", "write_table"]
