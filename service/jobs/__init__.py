"""Jobs: the durable queue, workers, result files and executors (local, Ray)."""
