"""The perception's evaluation: how a built (or only perceived) split compares with the paper.

* :mod:`~t2fpv_bench.card.split_card`: the dataset card of a split (paper Table IV) and the
  paper's Tables II and IV;
* :mod:`~t2fpv_bench.card.table2`: detection and tracking quality as in Table II (AP, AMOTA);
* :mod:`~t2fpv_bench.card.tracking_eval`: the tracker's CLEAR MOT / IDF1 counts (py-motmetrics);
* :mod:`~t2fpv_bench.card.diagnostics`: where the detection history error comes from;
* :mod:`~t2fpv_bench.card.kalman_fit`: the tracker's Kalman noise per fold, from its train split;
* :mod:`~t2fpv_bench.card.testcard`: the card of the test splits without writing a dataset
  (``python -m t2fpv_bench.card.testcard``).

It sits above the format, the windows and the assembly of :mod:`t2fpv_bench.dataset`, and
below its builder, which writes the card into the manifest.
"""
