"""Analysis and export: the paper's tables, statistics and figures from the study database.

Modules: ``load`` (the one DB read), ``tables`` (tidy tables), ``learning`` (learning
curves), ``adaptation`` (the adapted verdict), ``stats`` (paired comparisons across
subjects, per-subject Welch tests), ``crossover`` (the 2x2 mixed model), ``accuracy`` (error
rates), ``trajectories`` (nondimensional paths, mean paths), ``step_responses`` (Fig. 7),
``fig_offsets`` (Fig. 9), ``report_power`` (planning the next study: the fit and power
curves), ``export`` + ``bids`` (files), ``figures`` + ``report`` +
``report_sections`` (the page), ``bench`` (``batak bench export``). Everything except
``load``, ``export``, ``report``
and ``bench`` is pure functions over DataFrames.
"""

from batak.analysis.export import export_all, export_bids, export_table, read_table
from batak.analysis.load import StudyData, load_study
from batak.analysis.report import write_report
from batak.analysis.schema import TABLE_NAMES

__all__ = ["TABLE_NAMES", "StudyData", "export_all", "export_bids", "export_table",
           "load_study", "read_table", "write_report"]
