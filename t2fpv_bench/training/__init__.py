"""Training machinery of the benchmark runner: profiles (:mod:`.profiles`), the training loop
(:mod:`.loop`), checkpoints (:mod:`.checkpoint`) and result records (:mod:`.record`).
:mod:`t2fpv_bench.runner` puts them together."""
