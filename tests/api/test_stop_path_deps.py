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


def test_the_request_limit_holds_no_stop_path_and_every_other_route() -> None:
    # the stop paths (limits.STOP_PATHS) never wait for a turn: they are exactly the routes a
    # stop's credential opens, the e-stop and FES disable
    import re

    from fastapi.routing import APIRoute

    from tremorlab.api.app import API_PREFIX
    from tremorlab.api.limits import STOP_PATHS
    from tremorlab.api.routes import ROUTERS
    from tremorlab.api.routes.live import _stop_allowed

    seen = 0
    for route in (r for router in ROUTERS for r in router.routes):
        if not isinstance(route, APIRoute):
            continue
        path = API_PREFIX + re.sub(r"\{[^}]+\}", "7", route.path)
        stop = any(d.call is _stop_allowed for d in route.dependant.dependencies)
        held = not ("POST" in route.methods and STOP_PATHS.match(path))
        assert held != stop, route.path
        seen += stop
    assert seen == 2


def test_an_estop_with_a_credential_never_seen_does_not_wait_for_the_shared_pool(
    store: Any, clinician: Any, viewer: Any
) -> None:
    # every connection the other requests share is taken (a stall): before, the check of a
    # credential this server had not verified yet waited the pool's 30 s timeout, then
    # answered 503 and stopped nothing; the stops have connections of their own
    from tests.api.conftest import TestClient, make_settings
    from tests.api.test_live_api import API, stimulating_session
    from tremorlab.api.app import create_app
    from tremorlab.store import credentials
    from tremorlab.store.db import POOL_CONNECTIONS
    from tremorlab.store.models import User

    app = create_app(make_settings(store, live_isolation="thread"), store=store)
    with TestClient(app) as client:
        sid = stimulating_session(client, clinician)
        with store.session() as db:
            user = db.get(User, viewer.user.id)
            _token, fresh = credentials.create_api_token(db, actor=None, user=user, label="new")
            db.commit()
        held = [store.engine.connect() for _ in range(POOL_CONNECTIONS)]
        try:
            r = client.post(
                f"{API}/live/sessions/{sid}/estop", headers={"Authorization": f"Bearer {fresh}"}
            )
        finally:
            for connection in held:
                connection.close()
        assert r.status_code == 200, r.text
        assert r.json()["fes"]["state"] == "estopped"
