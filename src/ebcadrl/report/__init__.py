"""``python -m ebcadrl.report <run dirs | multirun dir> [--out DIR]``: the paper's tables and figures.

A *run* is a folder with ``config.yaml`` and ``eval/test/metrics.json`` and/or ``metrics/val.csv`` (what
``ebcadrl.train`` and ``ebcadrl.evaluate`` write); other folders given are searched recursively. Runs are
grouped by world (the paper's disc scene or the release scene, ``env=release entities=release``, told
from ``config.yaml``; the tables say which, and runs of two worlds are never pooled), by ``method`` and,
within a method and world, by the swept parameters (read from ``.hydra/overrides.yaml`` when every such
run has one, else by diffing the configs; ``seed`` is never a swept parameter). The runs of one group
are seeds: their per-episode test records are pooled for the tables and intervals, and the spread
across seeds is reported beside them.

Written to ``--out`` (default ``<dir>/report`` for one folder, else ``outputs/report``):

* ``table1.{md,tex,csv}`` — the paper's Table 1 (WS, SR, CR, CR(A/B/C/O), Time, DD(A/B/C)), one column
  per group, the best value of each row in bold;
* ``ablation.{md,tex,csv}`` — the ablation table (SR, CR(A/B/C/O), Reward, Time, Danger time);
* ``sweep.{md,csv}`` and ``sweep_<parameter>.{png,pdf}`` — when runs differ in overrides;
* ``curves.{png,pdf}`` — Figure 2: CR, SR, reward and WS against training episodes (validation from
  ``metrics/val.csv``; training from ``metrics/train.csv``, else the CSV logger's ``csv/*/scalars/train``);
* ``danger_distance.{png,pdf}`` — Figure 4: per-type density histograms of the test danger distances;
* ``report.md`` — everything above on one page.

One module per job: ``runs`` reads run folders, ``worlds`` tells a run's world, ``groups`` groups runs
into seeds of one setting and pools their test episodes, ``tables`` and ``figures`` write the outputs,
``build`` writes them all, ``cli`` is the command line (``ebcadrl-report``).
"""
