"""The stop routes never wait for anyio's shared worker threads: every dependency of the e-stop
and of FES disable runs on the event loop (async). A sync one (get_settings was) ran on those
threads, and with 70 ordinary requests in flight an e-stop on the main port took 27 s (a
hospital-IT review; 55 ms once it was async)."""

import inspect
from typing import Any


def _sync_dependencies(dependant: Any, path: list[str]) -> list[str]:
    found = []
    for dep in dependant.dependencies:
        call = dep.call
        name = getattr(call, "__name__", type(call).__name__)
        # a function, or an instance whose class's __call__ is (FastAPI's security schemes)
        method = inspect.getattr_static(type(call), "__call__", None)
        runs_async = inspect.iscoroutinefunction(call) or inspect.iscoroutinefunction(method)
        if call is not None and not runs_async:
            found.append(" -> ".join([*path, name]))
        found += _sync_dependencies(dep, [*path, name])
    return found


def test_every_dependency_of_a_stop_route_is_async() -> None:
    from fastapi.dependencies.utils import get_dependant

    from tremorlab.api.routes.live import disable_fes, estop

    for endpoint in (estop, disable_fes):
        assert inspect.iscoroutinefunction(endpoint), endpoint.__name__
        dependant = get_dependant(path="/live/sessions/{session_id}/x", call=endpoint)
        assert _sync_dependencies(dependant, [endpoint.__name__]) == []
