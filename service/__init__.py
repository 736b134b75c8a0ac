"""Study driver, queue, workers, FastAPI app, dashboard and CLI."""
