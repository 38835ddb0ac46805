"""``python -m ebcadrl.bench [sim|lookahead|train|eval|all]``: throughput of the pipeline (docs/design.md §9).

Sections (each prints a table and adds records to ``--json``):

* ``sim``: RVO2 itself (``pyrvo``, the ``bench`` extra; one core) on the same scene, ORCA agent-steps/s
  (``orca_bench.benchmark_orca``) as a ratio to it, and
  ``CrowdNavEnv`` env-steps/s with random actions (the step includes the oracle preview, i.e. the next
  ORCA solve), without resets and with the collector's ``step_and_maybe_reset``.
* ``lookahead``: ``OneStepLookahead`` decisions/s with the paper-size EB-CADRL network in float32 and
  bfloat16 autocast, the network's achieved GFLOP/s inside it, and a plain ``torch.mm`` roof over the
  same layer shapes and row counts, timed alternately with the lookahead.
* ``train``: SGD updates/s on a full replay buffer (``Trainer._update``), their achieved GFLOP/s against
  a ``torch.mm`` roof over the update's own forward and backward products (``roof``), and env-steps/s
  of the real training loop (``Trainer.reinforcement``) over a fixed time budget, acting in
  ``--precision`` and updating in ``--update-precision``, from ``--weights`` (e.g. the authors'
  network) or a random start.
* ``eval``: env-steps/s of greedy evaluation (``evaluate_policy``) on the test split.

``--compile`` adds the compiled variants (ORCA, ``policy.compile``: the frozen network through Inductor
and, in bfloat16 on a CPU with AMX, through the fused AMX kernel) beside the eager ones and makes the
train section's updates and acting compiled (``algo.compile``, ``policy.compile``).

Every record is ``{"name", "batch", "value", "unit", "device", "precision", ...extras}``; ``vs_b1`` is
the value divided by the B = 1 (serial) value of the same measurement when that was run too. Rates are
the median of ``repeats`` timed runs, each lasting about ``target_s`` seconds after warm-up.

One module per job: ``options`` (the settings), ``timing``, ``roof`` (FLOP counts and matmul roofs),
one module per section (``sim``, ``lookahead``, ``train``, ``eval``), ``output`` (the tables) and
``cli`` (``ebcadrl-bench``).
"""
