/* nao-lab dashboard: the page's part of the safety chain, shared by every page.
 *
 * - The link: a WebSocket to the server that reconnects for ever. The server sends at least
 *   every 250 ms (a heartbeat when the trial is silent), so a page that has heard nothing for
 *   SILENCE_LIMIT_MS knows its server, and the e-stop with it, is gone: the whole page then
 *   says NO CONNECTION: E-STOP UNAVAILABLE until it hears from the server again.
 * - The E-STOP: a plain POST /api/estop (never the WebSocket), on the press, on Escape
 *   anywhere. It is enabled only while a trial feeds the server and has not ended, and it
 *   shows the stop the trial reports, not just the click.
 *
 * The live page calls NaoLab.Safety.connect(() => "/ws?...", onMessage, onBinary) (the path
 * is asked anew at each reconnection; binary messages, its camera frames, go to onBinary and
 * count as news of the server too), NaoLab.Safety.send(object) to tell the server something
 * (its camera mode), and, from its messages, NaoLab.Safety.update({serving, state,
 * estopLatched, robotEstop}); the other pages call NaoLab.Safety.connectStatus() (the small
 * /ws/status stream).
 */
"use strict";

NaoLab.Safety = (() => {
  const { text } = NaoLab;
  /** Silence after which the server counts as gone [ms]: four missed heartbeats. */
  const SILENCE_LIMIT_MS = 1000;
  /** Wait before the next connection attempt [ms]: short, a lost e-stop must come back fast. */
  const RETRY_MS = 500;
  /** A connection attempt that has not opened by then is given up and tried again [ms]. */
  const CONNECT_TIMEOUT_MS = 2000;
  /** How long an open socket may wait for its first message before it is tried again [ms]:
   * the first is a snapshot, which a busy machine may take seconds to build and send (the
   * page says NO CONNECTION meanwhile all the same: it has heard nothing). */
  const FIRST_MESSAGE_TIMEOUT_MS = 5000;
  const WATCH_PERIOD_MS = 100;
  const FINAL_STATES = ["done", "refused", "aborted"];
  const PHASE_LABEL = {
    idle: "no trial",
    preflight: "pre-flight checks",
    move_to_start: "moving to the start",
    walk: "walking",
    stop: "stopping",
    stand: "confirming the stand",
    done: "done",
    refused: "refused",
    aborted: "aborted",
  };

  const status = {
    connected: false,
    connections: 0, // WebSocket connections opened (1 + reconnections)
    lastMessageAt: -Infinity,
    serving: null, // whether a trial feeds this server (null: not heard yet)
    state: { state: "idle" },
    estopLatched: false, // the server's e-stop latch
    robotEstop: false, // the trial's last tick reports its e-stop
    pressedMs: null, // when this page took the last press [ms since the epoch]
  };
  const press = { phase: "ready", error: null };
  const listeners = [];

  // ------------------------------------------------------------------ the page's furniture
  // built here so that every page carries the same E-STOP, first in the tab order
  const button = document.createElement("button");
  button.id = "estop";
  button.className = "estop";
  button.type = "button";
  button.accessKey = "s";
  button.title = "Emergency stop (Esc, or Enter / Space when focused)";
  button.setAttribute("aria-describedby", "estop-help");
  button.innerHTML = '<span class="estop-title">E-STOP</span><span class="estop-sub" id="estop-status">connecting…</span>';
  const help = document.createElement("p");
  help.id = "estop-help";
  help.className = "sr-only";
  help.textContent = "Stops the trial and the robot. Keyboard: Escape anywhere on the page.";
  const lost = document.createElement("div");
  lost.id = "no-connection";
  lost.className = "no-connection";
  lost.setAttribute("role", "alert");
  lost.hidden = true;
  lost.innerHTML = '<div class="no-connection-title">NO CONNECTION: E-STOP UNAVAILABLE</div>'
    + '<div class="no-connection-detail" id="no-connection-detail"></div>';
  document.body.prepend(button, help, lost);
  document.body.classList.add("has-estop");

  // ------------------------------------------------------------------ how a trial ended
  const phaseLabel = (state) => PHASE_LABEL[state] || String(state || "unknown");
  const isFinal = (state) => FINAL_STATES.includes(state);

  /** How an ended trial ended, in words: "aborted (e-stop) · robot standing (confirmed)". */
  function outcome(st) {
    if (!st || !isFinal(st.state)) return "";
    const how = st.reason ? `${st.state} (${st.reason})` : st.state;
    let standing = "robot's stand not confirmed";
    if (st.standing === true) standing = "robot standing (confirmed)";
    else if (st.standing === false) standing = "SAFE STOP FAILED: robot not confirmed standing";
    else if (st.state === "refused") standing = "nothing moved";
    return `${how} · ${standing}`;
  }

  /** The page of an ended trial's record, from its log's file name (null before it ended). */
  function recordHref(st) {
    if (!st || typeof st.log !== "string" || !st.log) return null;
    const name = st.log.split("/").pop().replace(/\.mcap$/, "");
    return NaoLab.withToken(`/trials/${encodeURIComponent(name)}`);
  }

  // ------------------------------------------------------------------ the link
  let socket = null;
  let openedAt = 0; // when the socket was created (connecting)
  let openAt = 0; // when it opened

  function wsUrl(path) {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    return `${scheme}//${location.host}${NaoLab.withToken(path)}`;
  }

  function connect(path, onMessage, onBinary) {
    const again = () => setTimeout(() => connect(path, onMessage, onBinary), RETRY_MS);
    let ws;
    try {
      ws = new WebSocket(wsUrl(typeof path === "function" ? path() : path));
    } catch (error) {
      again();
      return;
    }
    ws.binaryType = "arraybuffer";
    socket = ws;
    openedAt = performance.now();
    ws.onopen = () => {
      status.connections += 1;
      openAt = performance.now();
    };
    ws.onmessage = (event) => {
      status.lastMessageAt = performance.now();
      if (typeof event.data !== "string") {
        if (onBinary) onBinary(event.data);
        watch();
        return;
      }
      let msg;
      try {
        msg = JSON.parse(event.data);
      } catch (error) {
        return;
      }
      if (onMessage) onMessage(msg);
      watch();
    };
    ws.onclose = () => {
      if (socket !== ws) return;
      socket = null;
      watch();
      again();
    };
    ws.onerror = () => { /* onclose follows */ };
  }

  /** Send `message` (an object, as JSON) to the server on the open socket; false when there
   * is none (the next connection's path says it instead). */
  function send(message) {
    if (!socket || socket.readyState !== WebSocket.OPEN) return false;
    socket.send(JSON.stringify(message));
    return true;
  }

  /** Whether the server was heard from lately; closes a socket that went silent or hangs. */
  function watch() {
    const now = performance.now();
    const silentMs = now - status.lastMessageAt;
    // a new socket's silence counts from when it opened, not from the last socket's last message
    const heard = status.lastMessageAt > openAt;
    const socketSilentMs = now - (heard ? status.lastMessageAt : openAt);
    if (socket && socket.readyState === WebSocket.OPEN && socketSilentMs > (heard ? SILENCE_LIMIT_MS : FIRST_MESSAGE_TIMEOUT_MS)) {
      socket.close(); // onclose reconnects
    } else if (socket && socket.readyState === WebSocket.CONNECTING && now - openedAt > CONNECT_TIMEOUT_MS) {
      socket.close();
    }
    const connected = silentMs <= SILENCE_LIMIT_MS;
    const changed = connected !== status.connected;
    status.connected = connected;
    NaoLab.attr(lost, "hidden", connected);
    if (document.body.classList.contains("disconnected") === connected) document.body.classList.toggle("disconnected", !connected);
    // the page is left alone while connected: this runs ten times a second beside the trial
    if (!connected) {
      // a trial that ended closes its server with it: that silence is no alarm, its ending is the news
      const ended = isFinal(status.state.state);
      if (lost.classList.contains("ended") !== ended) lost.classList.toggle("ended", ended);
      lost.querySelector(".no-connection-title").textContent = ended ? `TRIAL ENDED: ${outcome(status.state)}` : "NO CONNECTION: E-STOP UNAVAILABLE";
      const silence = Number.isFinite(silentMs) ? `nothing from the dashboard server for ${(silentMs / 1000).toFixed(1)} s` : "the dashboard server has not answered yet";
      text("no-connection-detail", ended ? `the trial's server closed with it (${status.state.log || "no log"}) · nao-lab dashboard shows its record`
                                         : `${silence} · reconnecting… · stop the robot by other means`);
    }
    if (document.getElementById("ws-state")) {
      NaoLab.attr(text("ws-state", connected ? "live" : "reconnecting"), "data-ok", connected ? "yes" : "no");
      text("ws-detail", connected ? "" : `silent ${Number.isFinite(silentMs) ? (silentMs / 1000).toFixed(1) : "--"} s`);
    }
    if (changed) {
      render();
      listeners.forEach((listener) => listener(connected));
    }
  }
  setInterval(watch, WATCH_PERIOD_MS);
  // The link and the E-STOP never pause, hidden or not (the live page stops drawing when
  // hidden, not this). A browser slows a hidden page's timers to once a second: shown again,
  // the page judges its link at once rather than at the next slowed tick.
  document.addEventListener("visibilitychange", watch);

  /** For the pages without the live view: the server's status stream, into the E-STOP. */
  function connectStatus() {
    connect("/ws/status", (msg) => update({ serving: msg.live, state: msg.state, estopLatched: msg.estop }));
  }

  /** `listener(connected)` is called whenever the link comes or goes. */
  function onLink(listener) {
    listeners.push(listener);
  }

  // ------------------------------------------------------------------ the e-stop
  /** Take what the server says of the trial and its e-stop (fields left out are kept). */
  function update(fields) {
    for (const key of ["serving", "estopLatched", "robotEstop"]) {
      if (typeof fields[key] === "boolean") status[key] = fields[key];
    }
    if (fields.state && typeof fields.state.state === "string") status.state = fields.state;
    render();
  }

  /** Why a press cannot reach a trial now, or null when it can. */
  function unavailable() {
    if (status.serving === false) return "no trial running";
    if (isFinal(status.state.state)) return `no trial running · ended: ${outcome(status.state)}`;
    return null;
  }

  function render() {
    const st = status.state;
    const disabledWhy = status.connected ? unavailable() : null;
    let state = "ready";
    let sub = "press to stop the robot (Esc)";
    if (!status.connected) {
      state = "unavailable";
      sub = status.connections ? "UNAVAILABLE · no connection" : "connecting…";
    } else if (disabledWhy) {
      state = "disabled";
      sub = disabledWhy;
    } else if (press.phase === "sending") {
      state = "sending";
      sub = "sending…";
    } else if (press.phase === "error") {
      state = "error";
      sub = `NOT SENT (${press.error}) · press again`;
    } else if (status.robotEstop || st.reason === "e-stop") {
      state = "requested";
      sub = "E-STOP ENGAGED · stopping";
    } else if (press.phase === "requested" || status.estopLatched) {
      state = "requested";
      sub = "stop requested · waiting for the robot";
    }
    NaoLab.attr(button, "data-state", state);
    NaoLab.attr(button, "disabled", state === "disabled");
    NaoLab.attr(button, "aria-disabled", state === "disabled" || state === "unavailable");
    NaoLab.attr(button, "data-robot-stopped", isFinal(st.state));
    text("estop-status", sub);
  }

  async function pressEstop() {
    if (status.connected && unavailable()) return; // nothing to stop: the button says why
    // when the link is down the press is still tried: the POST may get through where the
    // WebSocket does not
    status.pressedMs = Date.now();
    press.phase = "sending";
    render();
    try {
      const response = await fetch("/api/estop", {
        method: "POST",
        headers: NaoLab.headers({ "Content-Type": "application/json" }),
        body: "{}",
        cache: "no-store",
      });
      if (!response.ok) throw new Error(`HTTP ${response.status}`);
      let body = null;
      try { body = await response.json(); } catch (error) { /* an empty answer is fine */ }
      status.estopLatched = !body || body.estop !== false;
      press.phase = "requested";
    } catch (error) {
      press.phase = "error";
      press.error = error.message || String(error);
    }
    render();
  }

  // an e-stop acts when pressed, not when released: pointerdown; Enter and Space on the
  // focused button arrive as a click, which a pointer's press has already handled
  let pointerPressAt = -Infinity;
  button.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    pointerPressAt = performance.now();
    pressEstop();
  });
  button.addEventListener("click", (event) => {
    event.preventDefault();
    if (performance.now() - pointerPressAt < 1500) return;
    pressEstop();
  });
  document.addEventListener("keydown", (event) => {
    if (event.key === "Escape" && !event.repeat) {
      event.preventDefault();
      pressEstop();
    }
  });

  render();
  // for tests and for debugging from the console
  window.naoLabSafety = status;
  return { connect, send, connectStatus, update, onLink, outcome, recordHref, phaseLabel, isFinal, status };
})();
