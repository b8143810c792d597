"""Analysis of evaluation results: statistics (:mod:`bevnav.analysis.stats`: Wilson and
bootstrap intervals, McNemar's exact test) and figures (:mod:`bevnav.analysis.figures`).
Evaluation itself (:mod:`bevnav.evaluate`) draws no figure."""
