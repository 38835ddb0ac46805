# SLURM array jobs through submitit: `python -m ebcadrl.train -m hydra/launcher=slurm +experiment=eb_cadrl ...`
# Adjust partition/account to your cluster, e.g. `hydra.launcher.partition=gpu`.
defaults:
  - submitit_slurm
partition: null
account: null
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
timeout_min: 720
array_parallelism: 32
# Requeue on preemption: the run resumes from its last checkpoint (`resume=true` is safe to leave on).
max_num_timeout: 3
