#!/bin/bash
# hdslc run over several GPUs and hosts with SLURM: one process per GPU, joined by
# jax.distributed. srun sets SLURM_NTASKS / SLURM_PROCID / SLURM_STEP_NODELIST, from
# which JAX derives the launch (coordinator: the first node of the step, on a port
# from the job id), so hdslc needs no launch flags. docs/scaling.md explains it.
#
#   sbatch examples/slurm_run.sbatch                 # the paper preset into runs/paper
#   sbatch --nodes=4 examples/slurm_run.sbatch        # 16 GPUs
#   PRESET=grid OUT=runs/grid sbatch examples/slurm_run.sbatch
#
# A killed or preempted job resumes: submit the same script again (same OUT).
#SBATCH --job-name=hdsl-run
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=4          # one task per GPU
#SBATCH --gpus-per-task=1
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
#SBATCH --output=hdsl-run-%j.log
#SBATCH --requeue                     # a node failure requeues the job; the rerun resumes from the checkpoints

set -euo pipefail
PRESET=${PRESET:-paper}
OUT=${OUT:-runs/paper}                # must be on a filesystem every node sees (home, scratch), not node-local /tmp

# The environment with hdsl and a CUDA build of jaxlib: adapt to your site.
# module load cuda/12
# source ~/venvs/hdsl/bin/activate

# Seconds to wait for every task to connect, and of silence after which a task counts as dead.
# With --peer-timeout S, a hung task ends the job within about S seconds; a dead one at once.
srun --kill-on-bad-exit=1 hdslc run --preset "$PRESET" --out "$OUT" --connect-timeout 600 --peer-timeout 120

# Without SLURM, the same launch by hand (here 2 processes on one machine, one GPU each):
#   CUDA_VISIBLE_DEVICES=0 hdslc run --out runs/p --coordinator 127.0.0.1:8476 --num-processes 2 --process-id 0 &
#   CUDA_VISIBLE_DEVICES=1 hdslc run --out runs/p --coordinator 127.0.0.1:8476 --num-processes 2 --process-id 1
