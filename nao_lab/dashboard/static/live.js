/* nao-lab dashboard: the live page. A snapshot then deltas over WebSocket (/ws, through
 * NaoLab.Safety's link); the E-STOP is NaoLab.Safety's (static/safety.js). */
"use strict";

(() => {
  const { fmt, isNum, text } = NaoLab;
  const Safety = NaoLab.Safety;

  // ------------------------------------------------------------------ state
  const live = {
    trial: null,
    checklist: null,
    state: { state: "idle", reason: null, message: null, standing: null, log: null, exit_code: null },
    tick: null,
    detections: null,
    frame: null,
    estopLatched: false, // the server's e-stop latch, in its snapshot and deltas
    series: { t: [], xb: [], xd: [], err: [], yb: [], yd: [] },
    footholds: [],
    rateSamples: [], // [wall ms, t_s] for the measured loop rate
    framesShown: 0, // camera frames shown since the page opened
  };

  function resetHistory() {
    for (const key of Object.keys(live.series)) live.series[key] = [];
    live.footholds = [];
    live.rateSamples = [];
    live.tick = null;
  }

  function addTicks(ticks) {
    const s = live.series;
    for (const tk of ticks) {
      if (!tk || !isNum(tk.t_s)) continue;
      const n = s.t.length;
      if (n && tk.t_s < s.t[n - 1] - 1e-9) {
        // time went back: a new trial's ticks
        resetHistory();
      } else if (n && Math.abs(tk.t_s - s.t[n - 1]) < 1e-9) {
        continue; // already have it
      }
      s.t.push(tk.t_s);
      s.xb.push(tk.x_b_m);
      s.xd.push(tk.x_d_m);
      s.err.push(isNum(tk.error_m) ? tk.error_m * 1000 : null);
      s.yb.push(tk.y_b_m);
      s.yd.push(tk.y_d_m);
      live.tick = tk;
    }
    if (live.tick) {
      const now = performance.now();
      live.rateSamples.push([now, live.tick.t_s]);
      while (live.rateSamples.length > 2 && now - live.rateSamples[0][0] > 3000) live.rateSamples.shift();
    }
  }

  // ------------------------------------------------------------------ messages
  function applySnapshot(msg) {
    resetHistory();
    live.trial = msg.trial || null;
    live.checklist = msg.checklist || null;
    if (msg.state) live.state = msg.state;
    live.detections = msg.detections || null;
    addTicks(msg.ticks || []);
    if (!live.tick && msg.tick) addTicks([msg.tick]);
    live.footholds = (msg.footholds || []).slice();
    if (msg.frame) newFrame(msg.frame);
    if (isNum(msg.frame_index)) newFrame({ index: msg.frame_index });
    if (typeof msg.estop === "boolean") live.estopLatched = msg.estop;
    if (typeof msg.live === "boolean") live.serving = msg.live;
    camera.view.detections = live.detections;
    markDirty("numbers", "plots", "camera");
  }

  function applyDelta(msg) {
    if (msg.trial) {
      const previous = live.trial;
      live.trial = msg.trial;
      if (previous && JSON.stringify(previous) !== JSON.stringify(msg.trial)) resetHistory();
    }
    if (msg.checklist) live.checklist = msg.checklist;
    if (msg.state) live.state = msg.state;
    if (msg.ticks) addTicks(msg.ticks);
    if (msg.tick) addTicks([msg.tick]);
    if (msg.footholds) live.footholds.push(...msg.footholds);
    if (msg.frame) newFrame(msg.frame);
    if (msg.detections) {
      live.detections = msg.detections;
      camera.view.detections = msg.detections;
      // drawn with the next frame when one is on its way, else over the shown one now
      if (camera.loading === null && camera.wanted === camera.view.index) markDirty("camera");
    }
    if (isNum(msg.frame_index)) newFrame({ index: msg.frame_index });
    if (typeof msg.estop === "boolean") live.estopLatched = msg.estop;
    if (typeof msg.live === "boolean") live.serving = msg.live;
    markDirty("numbers");
    if (msg.ticks || msg.tick || msg.footholds) markDirty("plots");
  }

  /** A message of messages.py as it is (a server that forwards them one by one). */
  function applyMessage(msg) {
    switch (msg.type) {
      case "snapshot": return applySnapshot(msg);
      case "delta": return applyDelta(msg);
      case "trial": return applyDelta({ trial: msg });
      case "checklist": return applyDelta({ checklist: msg });
      case "state": return applyDelta({ state: msg });
      case "tick": return applyDelta({ ticks: [msg] });
      case "foothold": return applyDelta({ footholds: [msg] });
      case "detections": return applyDelta({ detections: msg });
      case "frame": return applyDelta({ frame: msg });
      default: return undefined;
    }
  }

  /** One message of the server's stream, then the E-STOP told what it says of the trial. */
  function onMessage(msg) {
    if (Array.isArray(msg)) msg.forEach(applyMessage);
    else applyMessage(msg);
    const safety = live.tick && live.tick.safety;
    Safety.update({
      serving: live.serving, state: live.state, estopLatched: live.estopLatched, robotEstop: Boolean(safety && safety.estop),
    });
  }

  // ------------------------------------------------------------------ camera
  // Each new frame index is fetched once and drawn, with its overlay, on one canvas when
  // decoded: the shown frame never blanks while the next one loads, and a slow link skips
  // frames instead of queueing them.
  // At most 10 frames a second (the newest each time): live enough to watch a step, and
  // light enough for a lab laptop that also runs the trial.
  const MIN_FRAME_INTERVAL_MS = 100;
  const cameraBox = document.getElementById("camera");
  const camera = {
    view: new NaoLab.CameraView(document.getElementById("camera-picture"), cameraBox),
    loading: null, wanted: null, loads: [], lastRequest: -Infinity, timer: null,
  };

  function newFrame(frame) {
    if (!frame || !isNum(frame.index)) return;
    live.frame = frame;
    camera.wanted = frame.index;
    loadFrame();
  }

  async function loadFrame() {
    if (camera.loading !== null || camera.wanted === null || camera.wanted === camera.view.index) return;
    const wait = camera.lastRequest + MIN_FRAME_INTERVAL_MS - performance.now();
    if (wait > 0) {
      if (camera.timer === null) {
        camera.timer = setTimeout(() => {
          camera.timer = null;
          loadFrame();
        }, wait);
      }
      return;
    }
    const index = camera.wanted;
    camera.loading = index;
    camera.lastRequest = performance.now();
    try {
      const response = await fetch(`/api/camera.jpg?i=${encodeURIComponent(index)}`, { headers: NaoLab.headers(), cache: "no-store" });
      if (!response.ok) throw new Error(`HTTP ${response.status}`);
      const cam = live.trial && live.trial.camera;
      camera.view.size = cam ? [cam.width, cam.height] : null;
      const image = await NaoLab.decodeImage(await response.blob(), camera.view.drawWidth());
      camera.view.setImage(image, index);
      live.framesShown += 1;
      const now = performance.now();
      camera.loads.push(now);
      while (camera.loads.length > 2 && now - camera.loads[0] > 2000) camera.loads.shift();
      markDirty("camera");
      camera.loading = null;
      loadFrame();
    } catch (error) {
      camera.loading = null;
      setTimeout(loadFrame, 250);
    }
  }

  function renderCamera() {
    const cam = live.trial && live.trial.camera;
    camera.view.size = cam ? [cam.width, cam.height] : null;
    camera.view.path = live.trial && live.trial.path_px;
    camera.view.draw();
    const loads = camera.loads;
    const fps = loads.length > 1 ? (loads.length - 1) / ((loads[loads.length - 1] - loads[0]) / 1000) : null;
    text("camera-info", camera.view.index === null ? "no frame yet"
      : `frame ${camera.view.index} · ${fmt(fps, 1)} fps` + (cam && cam.source ? ` · ${cam.source}` : ""));
  }

  // ------------------------------------------------------------------ plots
  const plotX = NaoLab.makePlot(document.getElementById("plot-x"), {
    xLabel: "t [s]", yLabel: "x [m]",
    series: [{ label: "x_b", stroke: "#22c55e" }, { label: "x_d(t)", stroke: "#f8fafc", dash: [10, 6], width: 2 }],
  });
  const plotErr = NaoLab.makePlot(document.getElementById("plot-err"), {
    xLabel: "t [s]", yLabel: "error [mm]",
    series: [{ label: "x_b − x_d [mm]", stroke: "#facc15" }],
  });
  const plotY = NaoLab.makePlot(document.getElementById("plot-y"), {
    xLabel: "t [s]", yLabel: "y [m]",
    series: [{ label: "y_b", stroke: "#38bdf8" }, { label: "y_d", stroke: "#f8fafc", dash: [10, 6], width: 2 }],
  });
  const plotFeet = NaoLab.makePlot(document.getElementById("plot-feet"), {
    xLabel: "x [m]", yLabel: "y [m]", series: NaoLab.footholdSeries(),
  });

  function renderPlots() {
    const s = live.series;
    plotX.setData([s.t, s.xb, s.xd]);
    plotErr.setData([s.t, s.err]);
    plotY.setData([s.t, s.yb, s.yd]);
    plotFeet.setData(NaoLab.footholdData(s.xd, s.yd, live.footholds));
  }

  // ------------------------------------------------------------------ one render loop
  // Messages only mark what changed; one animation frame every 100 ms redraws all of it (the
  // plots every other time), so the browser composites at most 10 frames a second, and the
  // page stays light on a machine that also runs the trial.
  const RENDER_PERIOD_MS = 100;
  const PLOT_PERIOD_MS = 200;
  const dirty = { numbers: false, plots: false, camera: false };
  let lastPlots = -Infinity;
  let frameQueued = false;

  function markDirty(...parts) {
    for (const part of parts) dirty[part] = true;
  }

  function renderFrame() {
    frameQueued = false;
    const now = performance.now();
    if (dirty.camera) {
      dirty.camera = false;
      renderCamera();
    }
    if (dirty.numbers) {
      dirty.numbers = false;
      renderNumbers();
    }
    if (dirty.plots && now - lastPlots >= PLOT_PERIOD_MS - 20) {
      dirty.plots = false;
      lastPlots = now;
      renderPlots();
    }
  }

  setInterval(() => {
    if (!frameQueued && (dirty.camera || dirty.numbers || dirty.plots)) {
      frameQueued = true;
      requestAnimationFrame(renderFrame);
    }
  }, RENDER_PERIOD_MS);
  window.addEventListener("resize", () => markDirty("camera"));

  // ------------------------------------------------------------------ numbers
  function renderBanner() {
    const banner = document.getElementById("banner");
    const robot = live.trial && live.trial.robot;
    const kind = robot ? robot.kind || "real" : "none";
    banner.dataset.kind = kind;
    text("robot-kind", robot ? NaoLab.KIND_LABEL[kind] || kind.toUpperCase() : "NO TRIAL");
    if (!robot) {
      text("robot-detail", live.serving === false
        ? "no live trial here: this dashboard shows recorded trials" : "waiting for a trial");
    } else {
      const parts = [`backend ${robot.backend}`];
      if (robot.body_id) parts.push(`body ${robot.body_id}`);
      if (live.trial.config) parts.push(`config ${live.trial.config}`);
      if (kind === "real") parts.unshift("A REAL NAO MOVES");
      text("robot-detail", parts.join(" · "));
    }
    document.title = `nao-lab · ${robot ? NaoLab.KIND_LABEL[kind] || kind : "live"} · ${live.state.state}`;
  }

  function renderChecklist() {
    const list = document.getElementById("checklist");
    const items = live.checklist && live.checklist.items;
    const html = !items || !items.length
      ? '<li class="pending">no checklist yet</li>'
      : items.map((item) => {
        const cls = item.ok ? "ok" : "fail";
        const mark = item.ok ? "✔" : "✘";
        return `<li class="${cls}"><span class="mark">${mark}</span>${escapeHtml(item.name)}`
          + (item.detail ? `<span class="why">${escapeHtml(item.detail)}</span>` : "") + "</li>";
      }).join("");
    if (list.dataset.html !== html) {
      list.innerHTML = html;
      list.dataset.html = html;
    }
  }

  function escapeHtml(value) {
    return String(value).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
  }

  function measuredRate() {
    const samples = live.rateSamples;
    const rate = live.trial && live.trial.rate_hz;
    if (!isNum(rate) || samples.length < 2) return null;
    const [w0, t0] = samples[0];
    const [w1, t1] = samples[samples.length - 1];
    if (w1 - w0 < 500) return null;
    return (rate * (t1 - t0)) / ((w1 - w0) / 1000);
  }

  // A dashboard with no live trial (`nao-lab dashboard`, or one opened after run-trial has
  // ended) shows how the newest recorded trial ended, from its summary, with a link to it.
  const lastTrial = { row: null, asked: 0 };
  async function loadLastTrial() {
    lastTrial.asked = performance.now();
    try {
      const rows = await NaoLab.getJSON("/api/trials");
      lastTrial.row = Array.isArray(rows) && rows.length ? rows[0] : null;
    } catch (error) {
      lastTrial.row = null;
    }
    markDirty("numbers");
  }

  /** The newest recorded trial, for a dashboard that no trial feeds: [state, detail, href]. */
  function lastTrialPhase() {
    if (!lastTrial.asked) {
      loadLastTrial();
      setInterval(() => { if (live.serving === false && !live.trial) loadLastTrial(); }, 15000);
    }
    const row = lastTrial.row;
    if (!row) return ["idle", "no trial running: this dashboard shows the recorded trials", null];
    const ended = row.abort_reason ? "aborted" : row.summary === "ok" ? "done" : "recorded";
    const rms = isNum(row.rms_x_error_m) ? ` · rms x ${fmt(1000 * row.rms_x_error_m, 2)} mm` : "";
    const detail = `no trial running · last trial ${row.name}: ${row.mode || ""}${rms}` + (row.abort_reason ? ` · reason: ${row.abort_reason}` : "");
    return [ended, detail, NaoLab.withToken(`/trials/${encodeURIComponent(row.name)}`)];
  }

  /** The trial's phase, big, with how it ended and a link to its record once it has. */
  function renderPhase() {
    const st = live.state || { state: "idle" };
    const message = st.message ? ` · ${st.message}` : "";
    let [state, detail, href] = [st.state || "idle", st.reason ? `reason: ${st.reason}${message}` : st.message || "", null];
    if (!Safety.status.connected) {
      [state, detail] = ["unknown", "no connection: the phase is unknown until the dashboard server answers again"];
    } else if (Safety.isFinal(st.state)) {
      const exit = isNum(st.exit_code) ? ` · exit code ${st.exit_code}` : "";
      [detail, href] = [`ended: ${Safety.outcome(st)}${exit}${message}`, Safety.recordHref(st)];
    } else if (live.serving === false && !live.trial) {
      [state, detail, href] = lastTrialPhase();
    }
    const stateEl = text("trial-state", state === "unknown" ? "no connection" : Safety.phaseLabel(state));
    stateEl.dataset.state = state;
    text("trial-reason", detail);
    const link = document.getElementById("trial-record");
    link.hidden = !href;
    if (href) link.href = href;
  }

  function renderNumbers() {
    const tk = live.tick;
    const st = live.state || { state: "idle" };
    renderPhase();
    text("trial-message", st.message || "");

    const duration = (tk && tk.duration_s) || (live.trial && live.trial.duration_s);
    const elapsed = tk ? tk.t_s : 0;
    text("elapsed", fmt(elapsed, 1));
    text("duration", fmt(duration, 0));
    const pct = isNum(duration) && duration > 0 ? Math.max(0, Math.min(100, (100 * elapsed) / duration)) : 0;
    const progress = document.getElementById("progress");
    progress.setAttribute("aria-valuenow", pct.toFixed(0));
    progress.dataset.state = st.state || "idle";
    document.getElementById("progress-fill").style.width = `${pct.toFixed(1)}%`;

    const link = tk && tk.link;
    const linkEl = text("link-state", link ? (link.state === "n/a" ? "n/a" : link.state.toUpperCase()) : "--");
    linkEl.dataset.ok = !link || link.state === "n/a" ? "na" : link.state === "ok" ? "yes" : "no";
    text("link-latency", link && isNum(link.latency_ms) ? `latency ${fmt(link.latency_ms, 1)} ms` : "latency --");

    const safety = tk && tk.safety;
    const stoppedByEstop = st.reason === "e-stop" || (safety && safety.estop);
    let safetyText = safety ? String(safety.state).toUpperCase() : "--";
    let safetyOk = !safety ? "na" : safety.state === "ok" ? "yes" : "warn";
    if (Safety.isFinal(st.state)) {
      // an ended trial's safety is its stop: confirmed standing, or not
      safetyText = st.standing === true ? "STANDING" : st.standing === false ? "STOP FAILED" : "ENDED";
      safetyOk = st.standing === true && st.state === "done" ? "yes" : st.standing === true ? "warn" : "no";
    }
    if (stoppedByEstop) safetyOk = "no";
    if (!Safety.status.connected) [safetyText, safetyOk] = ["UNKNOWN", "no"];
    text("safety-state", safetyText).dataset.ok = safetyOk;
    text("estop-state", stoppedByEstop ? "E-STOP ENGAGED" : live.estopLatched ? "e-stop pressed" : "e-stop not pressed");

    text("x-b", fmt(tk && tk.x_b_m, 3, true));
    text("x-d", fmt(tk && tk.x_d_m, 3, true));
    text("x-err", fmt(tk && isNum(tk.error_m) ? tk.error_m * 1000 : null, 1, true));
    text("y-b", fmt(tk && tk.y_b_m, 3, true));
    text("phase-s", fmt(tk && tk.s, 2));
    const stance = text("stance", tk && tk.stance ? tk.stance.toUpperCase() : "--");
    stance.dataset.side = tk && tk.stance ? tk.stance : "";
    text("steps", tk && isNum(tk.step) ? String(tk.step) : "--");
    text("theta-source", tk && tk.theta_source ? tk.theta_source : "--");
    text("estimate-mode", tk && tk.estimate_mode ? `estimate ${tk.estimate_mode}` : "");
    const rate = measuredRate();
    text("loop-rate", fmt(rate !== null ? rate : live.trial && live.trial.rate_hz, 0));
    text("lateness", fmt(tk && tk.lateness_ms, 1));
    text("overruns", tk && isNum(tk.overruns) ? String(tk.overruns) : "--");
    text("lost-ticks", tk && isNum(tk.lost_ticks) ? `lost ticks ${tk.lost_ticks}` : "lost --");
    const share = tk && isNum(tk.frame_share) ? 100 * tk.frame_share : null;
    const shareEl = text("frame-share", fmt(share, 0));
    shareEl.dataset.ok = share === null ? "na" : share >= 80 ? "yes" : "no";
    renderBanner();
    renderChecklist();
  }

  document.getElementById("trials-link").href = NaoLab.withToken("/trials");

  // for tests and for debugging from the console
  window.naoLabLive = live;
  // a lost link changes what the page may claim (phase, safety): redraw them at once
  Safety.onLink(() => markDirty("numbers"));
  markDirty("numbers", "plots", "camera");
  Safety.connect("/ws", onMessage);
})();
