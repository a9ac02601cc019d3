"""Submissions, the leaderboard and HTML reports.

Everything here reads result records (and, for per-agent statistics and figures, predictions
files and the dataset) and never imports the training code.

* :mod:`~t2fpv_bench.reports.submissions`: leaderboard entries (run records or scored
  predictions files), written, verified and read back;
* :mod:`~t2fpv_bench.reports.groups`: entries grouped, pooled per method and ranked;
* :mod:`~t2fpv_bench.reports.leaderboard`: the groups rendered and written to ``results/``;
* :mod:`~t2fpv_bench.reports.report`: the HTML report of one or more runs;
* :mod:`~t2fpv_bench.reports.agents`: per-agent errors and the paired bootstrap;
* :mod:`~t2fpv_bench.reports.impute_compare`: two impute directories compared (the paired
  change in missing-point history error, with clustered intervals);
* :mod:`~t2fpv_bench.reports.figures`: inline SVG figures;
* :mod:`~t2fpv_bench.reports.paper`: the paper's published numbers;
* :mod:`~t2fpv_bench.reports.orderings`: how our 5-fold results compare with the paper's
  (rank agreement with Table III, the paper's orderings).
"""
