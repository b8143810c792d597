"""Analysis of evaluation results: statistics (:mod:`bevnav.analysis.stats`: Wilson and
bootstrap intervals, McNemar's exact test; :mod:`bevnav.analysis.aggregate`: the interquartile
mean, stratified bootstrap intervals and the probability of improvement over seeds and settings)
and figures (:mod:`bevnav.analysis.figures`). Evaluation itself (:mod:`bevnav.evaluate`) draws
no figure."""
