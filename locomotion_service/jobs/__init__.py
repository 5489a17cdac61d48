"""Running jobs: the runner the API submits to (runner: the in-process pool of pool.py, or the Celery
queue of queue.py), what a worker process does with a job (execute), the processes' start and memory
limits (process, cpus), and the budget a job is checked against before it is queued (budget)."""
