// The shell: who is signed in, the header and its navigation, the page of the route, and the
// e-stop that is on screen (and on the Esc key) whenever a live session runs.

import { useEffect, useState } from "preact/hooks";
import { get, onSessionExpired, request } from "./api/client";
import { live, type LiveStatus } from "./api/live";
import type { Me, User } from "./api/types";
import { EstopButton } from "./components/EstopButton";
import { Alert, Loading } from "./components/ui";
import { sentence } from "./lib/format";
import { type EstopResult, estopAlarming, estopSentence, installEstopKey, keepStopKeysOf, keyedSessions, onEstop, rememberSessions } from "./live/estop";
import { LivePage } from "./pages/Live";
import { Login } from "./pages/Login";
import { NewSession } from "./pages/NewSession";
import { PatientPage } from "./pages/Patient";
import { Patients } from "./pages/Patients";
import { ReportPage } from "./pages/Report";
import { SessionPage } from "./pages/Session";
import { TmdPage } from "./pages/Tmd";
import { Upload } from "./pages/Upload";
import { href, navigate, type Route, useRoute } from "./router";

const RUNNING = new Set(["previewing", "recording", "stopping"]);

/** Signed out (the sign-in ended during a live session): the e-stop of every session this tab
 * holds a stop key of (docs/live.md), until an e-stop finds it ended. */
function SignedOutEstop() {
  const [sessions, setSessions] = useState(keyedSessions);
  const [last, setLast] = useState<EstopResult | null>(null);
  useEffect(
    () =>
      onEstop((r) => {
        setLast(r);
        setSessions(keyedSessions()); // an ended session's key is forgotten by the e-stop
      }),
    [],
  );
  if (!sessions.length && !last) return null;
  const one = sessions.length === 1;
  return (
    <div class="live-bar live-strip" role="region" aria-label="Live sessions that may still be running, and their emergency stop">
      <div class="inner">
        <span class="title" data-testid="signed-out-estop">
          {!sessions.length
            ? "No live session is running any more."
            : `Live session${one ? "" : "s"} ${sessions.join(", ")} may still be running: ${one ? "its" : "their"} stimulation can be stopped here without signing in.`}
          {last ? (
            <span data-testid="signed-out-estop-result" role="status">
              {" "}
              {estopSentence(last)}
            </span>
          ) : null}
        </span>
        <span style={{ flex: 1 }} />
        {sessions.length ? <EstopButton sessions={sessions} /> : null}
      </div>
    </div>
  );
}

/** The running live sessions, polled every few seconds (none when the server has no live API;
 * after a failed poll, the ones last seen). */
function useRunningSessions(enabled: boolean): LiveStatus[] {
  const [running, setRunning] = useState<LiveStatus[]>([]);
  useEffect(() => {
    if (!enabled) return undefined;
    let stopped = false;
    let timer: ReturnType<typeof setTimeout> | undefined;
    const poll = async () => {
      try {
        const all = await live.list();
        keepStopKeysOf(all.map((s) => s.session_id)); // an ended session's key goes with it
        if (!stopped) setRunning(all.filter((s) => RUNNING.has(s.state)));
      } catch {
        // Keep the sessions last seen running: a failed poll (the database unavailable, a
        // network blip) says nothing about them, and their e-stop may well still work.
      }
      if (!stopped) timer = setTimeout(poll, 3000);
    };
    void poll();
    return () => {
      stopped = true;
      clearTimeout(timer);
    };
  }, [enabled]);
  return running;
}

function Page({ route, user }: { route: Route; user: User }) {
  // Each page of an id is its own component (key): nothing of one session's, report's or
  // patient's page (its state, a confirmation waiting, a stopped poll) carries over to another's.
  switch (route.page) {
    case "patients":
    case "login":
      return <Patients user={user} />;
    case "patient":
      return <PatientPage key={route.id} id={route.id} user={user} />;
    case "session":
      return <SessionPage key={route.id} id={route.id} user={user} />;
    case "new-live":
      return <NewSession patientId={route.patientId} user={user} />;
    case "live":
      return <LivePage key={route.id} id={route.id} user={user} showArm={route.showArm !== false} />;
    case "upload":
      return <Upload patientId={route.patientId} user={user} />;
    case "report":
      return <ReportPage key={route.id} id={route.id} user={user} />;
    case "tmd":
      return <TmdPage key={route.reportId} reportId={route.reportId} user={user} />;
    case "not-found":
      return (
        <main id="main">
          <h1>Page not found</h1>
          <p>
            There is no page at <code>{route.path}</code>. <a href={href({ page: "patients" })}>Go to the patients</a>.
          </p>
        </main>
      );
  }
}

function NavLink({ route, current, children }: { route: Route; current: Route; children: string }) {
  const active =
    route.page === current.page ||
    (route.page === "patients" && (current.page === "patient" || current.page === "session"));
  return (
    <a href={href(route)} aria-current={active ? "page" : undefined}>
      {children}
    </a>
  );
}

/** How long an e-stop's notice stands before a session's "armed" (re-armed) clears it, ms: more
 * than a poll of the running sessions (3 s) and its answer. */
const ESTOP_NOTICE_MIN_MS = 5000;

export function App() {
  const route = useRoute();
  const [user, setUser] = useState<User | null | undefined>(undefined);
  const [notice, setNotice] = useState<string | null>(null);
  const running = useRunningSessions(Boolean(user));
  // what the strip's e-stop (or Esc) did, shown under the strip: before, only a screen reader
  // heard it, and a failed e-stop showed nothing at all
  const [lastEstop, setLastEstop] = useState<EstopResult | null>(null);
  useEffect(() => onEstop(setLastEstop), []);
  // one of its sessions armed again (released and enabled): what that e-stop did is history, as
  // on the live page (before, "E-stop sent" stayed on every page while it stimulated again). A
  // poll sent before the e-stop may still say armed: only polls well after it count
  useEffect(() => {
    if (!lastEstop || Date.now() - lastEstop.at < ESTOP_NOTICE_MIN_MS) return;
    if (running.some((s) => lastEstop.sessions.includes(s.session_id) && s.fes?.state === "armed")) setLastEstop(null);
  }, [running, lastEstop]);

  useEffect(() => {
    get<Me>("auth/me")
      .then((me) => setUser(me.user))
      .catch(() => setUser(null));
    return onSessionExpired((detail) => {
      setUser(null);
      setNotice(`${sentence(detail) || "Your session has ended."} You will come back to this page.`);
    });
  }, []);

  useEffect(() => rememberSessions(running.map((s) => s.session_id)), [running]);
  // After signing in and on every new page, the keyboard starts at the page's content (a
  // screen reader reads it from there), not wherever the previous page's control was.
  const signedIn = Boolean(user);
  const routeKey = href(route);
  useEffect(() => {
    if (!signedIn) return;
    const main = document.getElementById("main");
    if (main && !main.contains(document.activeElement)) {
      main.setAttribute("tabindex", "-1");
      main.focus({ preventScroll: true });
    }
  }, [signedIn, routeKey]);
  useEffect(() => installEstopKey(), []);

  if (user === undefined) {
    return (
      <main id="main">
        <Loading />
      </main>
    );
  }
  if (user === null) {
    return (
      <>
        <header class="app-header">
          <span class="brand">TremorLab</span>
        </header>
        <SignedOutEstop />
        <Login
          notice={notice}
          onSignedIn={(u) => {
            setUser(u);
            setNotice(null);
            if (route.page === "login") navigate({ page: "patients" });
          }}
        />
      </>
    );
  }

  async function signOut() {
    try {
      await request("auth/logout", { method: "POST", anonymous: true });
    } finally {
      setNotice("You have signed out.");
      setUser(null);
    }
  }

  const onLivePage = route.page === "live";
  return (
    <>
      <a class="skip-link" href="#main">
        Skip to the page
      </a>
      <header class="app-header">
        <a class="brand" href={href({ page: "patients" })}>
          TremorLab
        </a>
        <nav aria-label="Main">
          <NavLink route={{ page: "patients" }} current={route}>
            Patients
          </NavLink>
          <NavLink route={{ page: "new-live", patientId: null }} current={route}>
            New live session
          </NavLink>
          <NavLink route={{ page: "upload", patientId: null }} current={route}>
            Upload
          </NavLink>
          {running.map((s) => (
            <a key={s.session_id} href={href({ page: "live", id: s.session_id })} aria-current={onLivePage && route.id === s.session_id ? "page" : undefined}>
              ● Live session {s.session_id}
            </a>
          ))}
        </nav>
        <span class="spacer" />
        <span class="who">
          {user.full_name || user.username} <span class="muted-on-dark role">({user.role})</span>
        </span>
        <button class="link" type="button" onClick={signOut}>
          Sign out
        </button>
      </header>
      {running.length && !onLivePage ? (
        <div class="live-bar live-strip" role="region" aria-label="Running live sessions and emergency stop">
          <div class="inner">
            <span class="title">
              {running.length === 1 ? "A live session is running" : `${running.length} live sessions are running`}:{" "}
              {running.map((s, i) => (
                <span key={s.session_id}>
                  {i ? ", " : ""}
                  <a href={href({ page: "live", id: s.session_id })}>session {s.session_id}</a>
                </span>
              ))}
            </span>
            <span style={{ flex: 1 }} />
            <EstopButton sessions={running.map((s) => s.session_id)} />
          </div>
          {lastEstop && lastEstop.sessions.some((id) => running.some((s) => s.session_id === id)) ? (
            // (while one of the sessions it went to still runs: not over another's)
            <div class="inner" data-testid="strip-estop-result">
              <Alert kind={estopAlarming(lastEstop) ? "error" : "ok"} live>
                {estopSentence(lastEstop)}
              </Alert>
            </div>
          ) : null}
        </div>
      ) : null}
      <Page route={route} user={user} />
    </>
  );
}
