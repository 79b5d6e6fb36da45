"""Many scenes at once (``flexgrasp batch``): jobs from scene folders, globs, JSONL files or a
benchmark split, run in this process or on Ray actors (:mod:`flexgrasp.pool`), one result
folder and one index row per job; a rerun skips the finished jobs."""

from flexgrasp.batch.jobs import BatchError, Job, collect_jobs
from flexgrasp.batch.run import run_batch

__all__ = ["BatchError", "Job", "collect_jobs", "run_batch"]
