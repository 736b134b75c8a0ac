"""The HTTP side: the FastAPI app, its dependencies, routes, dashboard page and static files."""
