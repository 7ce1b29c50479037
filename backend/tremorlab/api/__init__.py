"""TremorLab's REST API (FastAPI): :func:`tremorlab.api.app.create_app` builds it; ``tremorlab
serve`` runs it.

The package itself imports nothing: the processes the server spawns (the stop listener, the
report workers) import only their own modules from it, not the whole application (seconds of
start-up each)."""
