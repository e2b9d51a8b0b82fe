"""`/metrics`: the job store's counts in the Prometheus text format (queue depth, run times, failures)."""

from __future__ import annotations

from tuner.serve.store import JobStore

__all__ = ["metrics_text"]


def metrics_text(store: JobStore) -> str:
    """The store as Prometheus metrics (text exposition format 0.0.4)."""
    counts = store.counts()
    lines = [
        "# HELP quadtune_jobs Jobs in the store by state.", "# TYPE quadtune_jobs gauge",
        *(f'quadtune_jobs{{state="{s}"}} {n}' for s, n in counts.items()),
        "# HELP quadtune_queue_depth Jobs waiting for a worker.", "# TYPE quadtune_queue_depth gauge",
        f"quadtune_queue_depth {counts.get('queued', 0)}",
        "# HELP quadtune_job_duration_seconds Run time of finished jobs (started to finished), by command and state.",
        "# TYPE quadtune_job_duration_seconds summary",
    ]  # fmt: skip
    failures: dict[str, int] = {}
    for command, state, n, total in store.durations():
        labels = f'command="{command}",state="{state}"'
        lines += [f"quadtune_job_duration_seconds_count{{{labels}}} {n}",
                  f"quadtune_job_duration_seconds_sum{{{labels}}} {total:.3f}"]  # fmt: skip
        if state == "failed":
            failures[command] = failures.get(command, 0) + n
    lines += ["# HELP quadtune_job_failures Failed jobs in the store, by command.", "# TYPE quadtune_job_failures gauge",
              *(f'quadtune_job_failures{{command="{c}"}} {n}' for c, n in sorted(failures.items()))]  # fmt: skip
    return "\n".join(lines) + "\n"
