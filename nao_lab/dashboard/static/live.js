/* nao-lab dashboard: the live page. A snapshot then deltas over WebSocket (/ws, through
 * NaoLab.Safety's link); the E-STOP is NaoLab.Safety's (static/safety.js).
 *
 * The page shares a laptop with the trial it shows, so it costs what it must and no more:
 * - its plot history is bounded (MAX_POINTS a series, older points thinned): a redraw costs
 *   the same at 40 s and at 30 min;
 * - it draws only what changed, once per batch of news, never on a free-running timer: no
 *   new ticks, no plot redraw; no new camera frame, no camera redraw;
 * - hidden (another tab, a minimised window) it is sent no camera frame and draws nothing;
 *   the WebSocket, the connection watch and the E-STOP (safety.js) carry on regardless;
 * - its camera runs at 5 fps (the default), 10, 2 or not at all: the control beside the
 *   camera's title (remembered in localStorage), or ?camera=5 / full / 2 / off in the URL; the
 *   server pushes the frames on the page's socket at that rate, newest only.
 *
 * For a benchmark, or a curious operator at the console: window.naoLabLive is the page's
 * state, and window.naoLabLive.cost() says what the page has cost so far: {draws (plot
 * redraws), plotDraws (each plot's), cameraDraws, cameraReceived (frames the server sent), framesShown, messages, points (per series),
 * footholds, cameraMode, hidden}. The page starts on its own (headless included:
 * `chromium --headless=new --window-size=1920,1080 URL`), nothing needs a click.
 */
"use strict";

(() => {
  const { attr, fmt, isNum, text } = NaoLab;
  const Safety = NaoLab.Safety;

  // ------------------------------------------------------------------ bounds
  // Points a plot series holds. The plots are 700-900 px wide on a 1920x1080 screen: 2000
  // points are two or more per pixel column, so thinning shows nothing an operator could see,
  // and uPlot redraws 2000 points in a few ms on a laptop, whatever the trial's length (a
  // 30 min trial at 50 Hz is 90 000 ticks). When full, every other point of the older half
  // goes (as the server's live_state.py does): the newest 1000 ticks (20 s at 50 Hz) always
  // stay at full rate, older ones get coarser the older they are.
  const MAX_POINTS = 2000;
  // Footholds the x-y plot holds (two a second: 1000 is 8 min of walking at full detail).
  const MAX_FOOTHOLDS = 1000;

  // ------------------------------------------------------------------ state
  const live = {
    trial: null,
    alarm: null, // alarmKey() of the last news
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
    // what the page has cost since it opened (see cost())
    draws: 0, // plot redraws
    plotDraws: [0, 0, 0, 0], // redraws of each plot (x, error, y, footholds): those off screen are not redrawn
    cameraDraws: 0, // camera canvas redraws
    cameraReceived: 0, // camera frames the server sent
    messages: 0, // WebSocket messages applied
    cameraMode: null, // setCameraMode's, from the start
    hidden: false,
  };

  function resetHistory() {
    for (const key of Object.keys(live.series)) live.series[key] = [];
    live.footholds = [];
    live.rateSamples = [];
    live.tick = null;
  }

  /** At most `max` of `rows`: the newest half all, the older ones evenly thinned (the first kept). */
  function decimated(rows, max) {
    if (rows.length <= max) return rows;
    const recent = Math.floor(max / 2);
    const old = rows.length - recent;
    const stride = Math.ceil(old / (max - recent));
    const kept = [];
    for (let i = 0; i < old; i += stride) kept.push(rows[i]);
    for (let i = old; i < rows.length; i++) kept.push(rows[i]);
    return kept;
  }

  /** `values` with every other one of its first `half` gone. */
  function thinned(values, half) {
    const kept = [];
    for (let i = 0; i < half; i += 2) kept.push(values[i]);
    for (let i = half; i < values.length; i++) kept.push(values[i]);
    return kept;
  }

  /** Keep the series within MAX_POINTS: thin their older half, as often as it takes. */
  function boundSeries() {
    const s = live.series;
    while (s.t.length > MAX_POINTS) {
      const half = Math.floor(s.t.length / 2);
      for (const key of Object.keys(s)) s[key] = thinned(s[key], half);
    }
  }

  /** Keep the footholds within MAX_FOOTHOLDS: thin their older half by pairs (a left and a
   * right foot each), so both feet's marks stay along the whole path. */
  function boundFootholds() {
    while (live.footholds.length > MAX_FOOTHOLDS) {
      const half = 4 * Math.floor(live.footholds.length / 8); // pairs of pairs
      live.footholds = live.footholds.filter((_, i) => i >= half || Math.floor(i / 2) % 2 === 0);
    }
  }

  function addFootholds(footholds) {
    live.footholds = live.footholds.concat(footholds);
    boundFootholds();
  }

  function addTicks(ticks) {
    const s = live.series;
    // a long batch (a snapshot from a server that sends all it has) is thinned evenly on
    // arrival; the last row, the complete tick, is always kept
    for (const tk of decimated(ticks, MAX_POINTS)) {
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
    boundSeries();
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
    addFootholds(msg.footholds || []);
    if (msg.detections) newDetections(msg.detections);
    if (msg.frame) newFrame(msg.frame);
    if (isNum(msg.frame_index)) newFrame({ index: msg.frame_index });
    if (typeof msg.estop === "boolean") live.estopLatched = msg.estop;
    if (typeof msg.live === "boolean") live.serving = msg.live;
    markDirty("numbers", "plots", "camera");
  }

  // The keys of a delta that tell nothing new: a heartbeat has only these.
  const QUIET_KEYS = new Set(["type", "cursor", "since", "generation", "estop", "live"]);

  function applyDelta(msg) {
    const news = Object.keys(msg).some((key) => !QUIET_KEYS.has(key))
      || (typeof msg.estop === "boolean" && msg.estop !== live.estopLatched)
      || (typeof msg.live === "boolean" && msg.live !== live.serving);
    if (msg.trial) {
      const previous = live.trial;
      live.trial = msg.trial;
      if (previous && JSON.stringify(previous) !== JSON.stringify(msg.trial)) resetHistory();
    }
    if (msg.checklist) live.checklist = msg.checklist;
    if (msg.state) live.state = msg.state;
    if (msg.ticks) addTicks(msg.ticks);
    if (msg.tick) addTicks([msg.tick]);
    if (msg.footholds) addFootholds(msg.footholds);
    if (msg.detections) newDetections(msg.detections);
    if (msg.frame) newFrame(msg.frame);
    if (isNum(msg.frame_index)) newFrame({ index: msg.frame_index });
    if (typeof msg.estop === "boolean") live.estopLatched = msg.estop;
    if (typeof msg.live === "boolean") live.serving = msg.live;
    if (news) markDirty("numbers"); // a heartbeat changes nothing on screen
    const alarm = alarmKey();
    if (alarm !== live.alarm) {
      live.alarm = alarm;
      drawSoon("numbers"); // the phase, the safety, the link: shown at once, not in the numbers' turn
    }
    if (msg.ticks || msg.tick || msg.footholds) markDirty("plots");
  }

  /** What an operator must see change at once: the phase, the safety and the e-stop, the
   * robot link, degraded or not, a live trial or none. */
  function alarmKey() {
    const tk = live.tick;
    return [live.state && live.state.state, tk && tk.safety && tk.safety.state, tk && tk.safety && tk.safety.estop,
      tk && tk.link && tk.link.state, tk && tk.degraded, live.estopLatched, live.serving].join("|");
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
    live.messages += 1;
    if (Array.isArray(msg)) msg.forEach(applyMessage);
    else applyMessage(msg);
    if (isHidden()) renderTitle(); // the tab's title tells the phase, seen or not
    const safety = live.tick && live.tick.safety;
    Safety.update({
      serving: live.serving, state: live.state, estopLatched: live.estopLatched, robotEstop: Boolean(safety && safety.estop),
    });
  }

  // ------------------------------------------------------------------ hidden pages
  // A page nobody sees fetches no camera image and draws nothing; it still takes the
  // server's messages (cheap: they only extend the bounded history), so when shown again it
  // redraws once from what it kept and is current at once.
  const isHidden = () => document.visibilityState === "hidden";

  function onVisibility() {
    live.hidden = isHidden();
    Safety.send({ camera: cameraModeNow() }); // hidden: no frames
    if (!live.hidden) markDirty("numbers", "plots", "camera");
  }
  document.addEventListener("visibilitychange", onVisibility);

  // ------------------------------------------------------------------ camera mode
  // full: 10 frames a second; "5", the default: five a second, enough to watch a step (a
  // step takes 0.5 s or more) at half the camera's cost: each frame costs a headless
  // 1920x1080 page 10-12 ms of decoding, drawing and software compositing, on the laptop that
  // also runs the trial (the page at 10 fps, numbers 5 times a second: 0.17-0.20 of a core;
  // at these defaults: 0.10-0.11, side by side); "2": two a second, the light mode; off: no
  // camera image is ever sent. The server paces the frames (app.py CAMERA_MODES); the page
  // tells it its mode.
  const CAMERA_MODES = {
    full: { intervalMs: 100, label: "10 fps" },
    5: { intervalMs: 200, label: "5 fps" },
    2: { intervalMs: 500, label: "2 fps · light mode" },
    off: { intervalMs: null, label: "off · light mode" },
  };
  const DEFAULT_CAMERA_MODE = "5";
  const CAMERA_MODE_KEY = "naoLab.cameraMode";

  /** The mode the server is to send frames at now: none while the page is hidden. */
  const cameraModeNow = () => (isHidden() ? "off" : live.cameraMode);

  /** The URL's ?camera=..., else the one chosen last on this browser, else 5 fps. */
  function initialCameraMode() {
    const asked = new URLSearchParams(location.search).get("camera");
    if (asked !== null && Object.hasOwn(CAMERA_MODES, asked)) return asked;
    try {
      const stored = localStorage.getItem(CAMERA_MODE_KEY);
      if (stored !== null && Object.hasOwn(CAMERA_MODES, stored)) return stored;
    } catch (error) { /* no storage (a private window): the default */ }
    return DEFAULT_CAMERA_MODE;
  }

  /** Remember a mode chosen on the page; a URL that names another is changed to match. */
  function rememberCameraMode(mode) {
    try {
      localStorage.setItem(CAMERA_MODE_KEY, mode);
    } catch (error) { /* not remembered: it still applies to this page */ }
    const url = new URL(location.href);
    if (url.searchParams.has("camera")) {
      url.searchParams.set("camera", mode);
      history.replaceState(history.state, "", url);
    }
  }

  function setCameraMode(mode) {
    live.cameraMode = mode;
    attr(document.body, "data-camera", mode);
    select.value = mode;
    text("camera-empty", mode === "off" ? "camera off (light mode): no images are sent" : "no camera frame yet");
    if (mode === "off") {
      camera.view.clear();
      camera.shownStamp = null;
      camera.waiting = null;
    }
    Safety.send({ camera: cameraModeNow() }); // before the socket opens, its path says it
    markDirty("camera");
  }

  const select = document.getElementById("camera-mode");
  select.addEventListener("change", () => {
    rememberCameraMode(select.value);
    setCameraMode(select.value);
  });

  // ------------------------------------------------------------------ camera
  // The server pushes the camera's newest frames on the page's own socket, as binary
  // messages, at the rate the page asked for (its camera mode; none while hidden): one HTTP
  // request per frame cost a headless 1080p page more CPU than decoding the frame. A frame
  // waits in a single slot (a newer one replaces it) until the camera is due to be drawn
  // again (PERIOD_MS.camera after the last shown), and only then is it decoded and drawn, with
  // its overlay, on one canvas: frames that come in bursts (the server's pushes and the
  // encoder's frames beat against each other) are skipped undecoded, not decoded to be
  // replaced before they are drawn, which had doubled the page's decoding. A slow page skips
  // frames instead of queueing them and the shown frame never blanks. The canvas is drawn
  // only when a frame arrived (or the overlay of the frame shown), never on a timer.
  const cameraBox = document.getElementById("camera");
  const camera = {
    view: new NaoLab.CameraView(document.getElementById("camera-picture"), cameraBox),
    decoding: false, waiting: null, loads: [], dueTimer: null,
    decodedAt: -Infinity, // when the last frame began to decode [performance.now() ms]
    shownStamp: null, // the stamp [ns] of the frame shown
    recentDetections: [], // the last detections, to draw each frame with its own
  };
  const RECENT_DETECTIONS = 32;
  const headerText = new TextDecoder();

  /** The server's newest frame index (from its messages): what the camera's title tells. */
  function newFrame(frame) {
    if (!frame || !isNum(frame.index)) return;
    live.frame = frame;
  }

  function newDetections(detections) {
    live.detections = detections;
    camera.recentDetections.push(detections);
    if (camera.recentDetections.length > RECENT_DETECTIONS) camera.recentDetections.shift();
    // the overlay of the frame on screen came after it: drawn over it now, once
    if (isNum(camera.shownStamp) && Number(detections.stamp_ns) === camera.shownStamp) {
      camera.view.detections = detections;
      markDirty("camera");
    }
  }

  /** The detections of the frame taken at `stamp` [ns]: the newest not after it. */
  function detectionsFor(stamp) {
    const recent = camera.recentDetections;
    if (!isNum(stamp)) return live.detections;
    let best = null;
    for (const detections of recent) {
      if (Number(detections.stamp_ns) <= stamp) best = detections;
    }
    return best || recent[0] || live.detections;
  }

  /** A binary message of the server: a camera frame (app.py camera_message: the length of a
   * JSON header, 4 bytes little-endian, the header, then the JPEG). */
  function onBinary(buffer) {
    live.cameraReceived += 1;
    let header;
    try {
      const length = new DataView(buffer).getUint32(0, true);
      header = JSON.parse(headerText.decode(new Uint8Array(buffer, 4, length)));
      header.jpeg = new Uint8Array(buffer, 4 + length);
    } catch (error) {
      return; // not a frame of ours
    }
    if (header.type !== "camera" || cameraModeNow() === "off") return;
    camera.waiting = header; // the newest only
    nextFrame();
  }

  /** Decode the waiting frame if the camera is due, else once it is. */
  function nextFrame() {
    if (camera.decoding || camera.dueTimer !== null || !camera.waiting) return;
    // the whole period (no animation frame's slack): a frame that comes early waits a few ms
    const wait = camera.decodedAt + PERIOD_MS.camera - performance.now();
    if (wait > 0) {
      camera.dueTimer = setTimeout(() => {
        camera.dueTimer = null;
        nextFrame();
      }, wait);
      return;
    }
    const frame = camera.waiting;
    camera.waiting = null;
    showFrame(frame);
  }

  async function showFrame(frame) {
    camera.decoding = true;
    camera.decodedAt = performance.now();
    try {
      const cam = live.trial && live.trial.camera;
      camera.view.size = cam ? [cam.width, cam.height] : null;
      const image = await NaoLab.decodeImage(frame.jpeg, camera.view.drawWidth());
      if (cameraModeNow() === "off") {
        if (image.close) image.close(); // turned off, or hidden, while it decoded
      } else {
        camera.view.setImage(image, frame.index);
        camera.shownStamp = isNum(frame.stamp_ns) ? frame.stamp_ns : null;
        camera.view.detections = detectionsFor(camera.shownStamp);
        live.framesShown += 1;
        const now = performance.now();
        camera.loads.push(now);
        while (camera.loads.length > 2 && now - camera.loads[0] > 2000) camera.loads.shift();
        markDirty("camera");
      }
    } catch (error) {
      /* a frame that does not decode is skipped: the next one comes within 100 ms */
    }
    camera.decoding = false;
    nextFrame();
  }

  function renderCamera() {
    live.cameraDraws += 1;
    const cam = live.trial && live.trial.camera;
    camera.view.size = cam ? [cam.width, cam.height] : null;
    camera.view.path = live.trial && live.trial.path_px;
    camera.view.draw();
    renderCameraInfo(false);
  }

  // The camera's caption (frame number, fps shown) changes with every frame; re-laid out and
  // re-rastered ten times a second it cost the page more than the numbers' panel. It follows
  // at INFO_PERIOD_MS, and at once when the mode or the source changes.
  const INFO_PERIOD_MS = 500;
  const cameraInfo = { at: -Infinity, key: null, timer: null };
  function renderCameraInfo(force) {
    const cam = live.trial && live.trial.camera;
    const mode = CAMERA_MODES[live.cameraMode].label;
    const key = `${live.cameraMode} ${camera.view.index === null} ${cam && cam.source}`;
    const now = performance.now();
    if (!force && key === cameraInfo.key && now - cameraInfo.at < INFO_PERIOD_MS) {
      // the last frame's caption comes too, once its period is over
      if (cameraInfo.timer === null) {
        cameraInfo.timer = setTimeout(() => {
          cameraInfo.timer = null;
          renderCameraInfo(true);
        }, cameraInfo.at + INFO_PERIOD_MS - now);
      }
      return;
    }
    clearTimeout(cameraInfo.timer);
    cameraInfo.timer = null;
    cameraInfo.at = now;
    cameraInfo.key = key;
    const loads = camera.loads;
    const fps = loads.length > 1 ? (loads.length - 1) / ((loads[loads.length - 1] - loads[0]) / 1000) : null;
    if (live.cameraMode === "off") text("camera-info", `camera ${mode}`);
    else if (camera.view.index === null) text("camera-info", `no frame yet (${mode})`);
    else text("camera-info", `frame ${camera.view.index} · ${fmt(fps, 1)} fps shown (${mode})` + (cam && cam.source ? ` · ${cam.source}` : ""));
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

  // A plot scrolled out of the window is not redrawn (at 1920x1080 two of the four are below
  // the fold): each redraw is uPlot's work and a canvas copied to the compositor for nothing
  // seen. It is drawn as it comes into view. Without IntersectionObserver every plot draws.
  const PLOTS = [
    { plot: plotX, data: (s) => [s.t, s.xb, s.xd] },
    { plot: plotErr, data: (s) => [s.t, s.err] },
    { plot: plotY, data: (s) => [s.t, s.yb, s.yd] },
    { plot: plotFeet, data: (s) => NaoLab.footholdData(s.xd, s.yd, live.footholds) },
  ];
  const onScreen = NaoLab.watchOnScreen(PLOTS.map(({ plot }) => plot.root), () => markDirty("plots"));

  function renderPlots() {
    live.draws += 1;
    PLOTS.forEach(({ plot, data }, i) => {
      if (!onScreen(plot.root)) return;
      plot.setData(data(live.series));
      live.plotDraws[i] += 1;
    });
  }

  // ------------------------------------------------------------------ drawing, on news only
  // Messages only mark what changed and ask for one animation frame (at most one pending);
  // it draws the marked parts, each no more often than its period: the camera as its frames
  // come (10 a second at most), numbers and plots 2.5 times a second (a plot of the whole
  // trial moves a pixel or two in 400 ms; each redrawn plot canvas is copied whole to the
  // compositor, 1-2 ms apiece on a laptop without GPU compositing). The numbers' panels are
  // re-laid out, re-rastered and composited at each turn: at 5 a second they cost a headless
  // 1080p page 0.02-0.03 of a core more than at 2.5, side by side, and a number read from two
  // metres needs no more; a change of phase, safety, e-stop or link is drawn at once
  // (drawSoon). A part nearly due is drawn in the frame another part needs (one composite
  // for all: every frame costs a headless 1080p page ~5 ms to composite). Nothing marked,
  // nothing runs: a silent trial costs the page nothing but its heartbeats.
  const PERIOD_MS = { numbers: 400, camera: 100, plots: 400 };
  const EARLY_SHARE = 0.6; // a part this far into its period joins a frame drawn anyway
  const SLACK_MS = 20; // an animation frame comes up to a frame early or late
  const dirty = { numbers: false, plots: false, camera: false };
  const lastDrawn = { numbers: -Infinity, plots: -Infinity, camera: -Infinity };
  const RENDERERS = { numbers: renderNumbers, plots: renderPlots, camera: renderCamera };
  let frameQueued = false;
  let wakeTimer = null;
  let wakeAt = Infinity; // when wakeTimer fires [performance.now() ms]

  function markDirty(...parts) {
    for (const part of parts) dirty[part] = true;
    scheduleFrame();
  }

  /** Draw a part in the next animation frame, whatever its turn. */
  function drawSoon(part) {
    lastDrawn[part] = -Infinity; // due now: scheduleFrame asks for a frame, whatever it waited for
    markDirty(part);
  }

  /** One animation frame for what is marked, when the soonest of it is due. A part marked
   * while the page waits for a later one moves the wake-up earlier: waiting for the plots'
   * turn had held back every other camera frame (5-6 of the 10 a second drawn). */
  function scheduleFrame() {
    if (frameQueued || isHidden()) return;
    const marked = Object.keys(dirty).filter((part) => dirty[part]);
    if (!marked.length) return;
    const now = performance.now();
    const wait = Math.min(...marked.map((part) => lastDrawn[part] + PERIOD_MS[part] - SLACK_MS - now));
    if (wait > 0) {
      if (wakeTimer !== null && wakeAt <= now + wait) return;
      clearTimeout(wakeTimer);
      wakeAt = now + wait;
      wakeTimer = setTimeout(() => {
        wakeTimer = null;
        wakeAt = Infinity;
        scheduleFrame();
      }, wait);
      return;
    }
    clearTimeout(wakeTimer);
    wakeTimer = null;
    wakeAt = Infinity;
    frameQueued = true;
    requestAnimationFrame(renderFrame);
  }

  function renderFrame() {
    frameQueued = false;
    if (isHidden()) return; // drawn once when shown again
    const now = performance.now();
    const parts = Object.keys(RENDERERS).filter((part) => dirty[part]);
    const due = (part, share) => now - lastDrawn[part] >= share * PERIOD_MS[part] - SLACK_MS;
    if (parts.some((part) => due(part, 1))) {
      for (const part of parts.filter((p) => due(p, EARLY_SHARE))) {
        dirty[part] = false;
        lastDrawn[part] = now;
        RENDERERS[part]();
      }
    }
    scheduleFrame(); // what is still marked and not yet due
  }

  window.addEventListener("resize", () => markDirty("camera"));

  // ------------------------------------------------------------------ numbers
  // The hottest joint motors (NAOqi's states: 0 regular, 1 hot, 2 very hot, 3 critically
  // hot): a hot joint has its torque limited, as NAOqi does, and may end the walk.
  const TEMPERATURE_OK = ["yes", "warn", "no", "no"];
  const TEMPERATURE_STATE = ["", " HOT", " VERY HOT", " CRITICAL"];
  function renderHottest(tk) {
    const hottest = tk && Array.isArray(tk.hottest) ? tk.hottest : null;
    if (!hottest || !hottest.length) {
      attr(text("hot-joint", tk ? "n/a" : "--"), "data-ok", "na");
      text("hot-joints-detail", tk ? "no temperatures from this robot" : "temperatures --");
      return;
    }
    const [first, ...rest] = hottest;
    const state = Math.max(0, Math.min(3, Number(first.state) || 0));
    attr(text("hot-joint", `${first.joint} ${fmt(first.temperature_c, 0)} °C${TEMPERATURE_STATE[state]}`), "data-ok", TEMPERATURE_OK[state]);
    text("hot-joints-detail", rest.length ? rest.map((j) => `${j.joint} ${fmt(j.temperature_c, 0)} °C`).join(" · ") : "");
  }

  function renderBanner() {
    const banner = document.getElementById("banner");
    const robot = live.trial && live.trial.robot;
    const kind = robot ? robot.kind || "real" : "none";
    attr(banner, "data-kind", kind);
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
    renderTitle();
  }

  function renderTitle() {
    const robot = live.trial && live.trial.robot;
    const kind = robot ? robot.kind || "real" : "none";
    const title = `nao-lab · ${robot ? NaoLab.KIND_LABEL[kind] || kind : "live"} · ${live.state.state}`;
    if (document.title !== title) document.title = title;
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
      setInterval(() => { if (live.serving === false && !live.trial && !isHidden()) loadLastTrial(); }, 15000);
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
    attr(stateEl, "data-state", state);
    text("trial-reason", detail);
    const link = document.getElementById("trial-record");
    attr(link, "hidden", !href);
    if (href) link.href = href;
  }

  /** DEGRADED, with why, while the last tick says the trial runs degraded (a tick without
   * the field, from an older trial, says nothing: no badge). */
  function renderDegraded(tk) {
    const degraded = Boolean(tk && tk.degraded === true);
    const badge = document.getElementById("degraded");
    attr(badge, "hidden", !degraded);
    const reasons = degraded && Array.isArray(tk.degraded_reasons) ? tk.degraded_reasons.map(String) : [];
    text("degraded-reasons", reasons.join(" · "));
  }

  function renderNumbers() {
    const tk = live.tick;
    const st = live.state || { state: "idle" };
    renderPhase();
    renderDegraded(tk);
    text("trial-message", st.message || "");

    const duration = (tk && tk.duration_s) || (live.trial && live.trial.duration_s);
    const elapsed = tk ? tk.t_s : 0;
    text("elapsed", fmt(elapsed, 1));
    text("duration", fmt(duration, 0));
    const pct = isNum(duration) && duration > 0 ? Math.max(0, Math.min(100, (100 * elapsed) / duration)) : 0;
    const progress = document.getElementById("progress");
    attr(progress, "aria-valuenow", pct.toFixed(0));
    attr(progress, "data-state", st.state || "idle");
    document.getElementById("progress-fill").style.width = `${pct.toFixed(1)}%`;

    const link = tk && tk.link;
    const linkEl = text("link-state", link ? (link.state === "n/a" ? "n/a" : link.state.toUpperCase()) : "--");
    attr(linkEl, "data-ok", !link || link.state === "n/a" ? "na" : link.state === "ok" ? "yes" : "no");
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
    attr(text("safety-state", safetyText), "data-ok", safetyOk);
    text("estop-state", stoppedByEstop ? "E-STOP ENGAGED" : live.estopLatched ? "e-stop pressed" : "e-stop not pressed");

    renderHottest(tk);

    text("x-b", fmt(tk && tk.x_b_m, 3, true));
    text("x-d", fmt(tk && tk.x_d_m, 3, true));
    text("x-err", fmt(tk && isNum(tk.error_m) ? tk.error_m * 1000 : null, 1, true));
    text("y-b", fmt(tk && tk.y_b_m, 3, true));
    text("phase-s", fmt(tk && tk.s, 2));
    const stance = text("stance", tk && tk.stance ? tk.stance.toUpperCase() : "--");
    attr(stance, "data-side", tk && tk.stance ? tk.stance : "");
    text("steps", tk && isNum(tk.step) ? String(tk.step) : "--");
    // landings the kinematics saw and the foot sensors did not (the weight did not move)
    const refused = tk && isNum(tk.refused_landings) ? tk.refused_landings : 0;
    attr(text("refused-landings", refused ? `${refused} landing${refused === 1 ? "" : "s"} refused` : ""), "data-ok", refused ? "warn" : "na");
    text("theta-source", tk && tk.theta_source ? tk.theta_source : "--");
    text("estimate-mode", tk && tk.estimate_mode ? `estimate ${tk.estimate_mode}` : "");
    const rate = measuredRate();
    text("loop-rate", fmt(rate !== null ? rate : live.trial && live.trial.rate_hz, 0));
    text("lateness", fmt(tk && tk.lateness_ms, 1));
    text("overruns", tk && isNum(tk.overruns) ? String(tk.overruns) : "--");
    text("lost-ticks", tk && isNum(tk.lost_ticks) ? `lost ticks ${tk.lost_ticks}` : "lost --");
    const share = tk && isNum(tk.frame_share) ? 100 * tk.frame_share : null;
    const shareEl = text("frame-share", fmt(share, 0));
    attr(shareEl, "data-ok", share === null ? "na" : share >= 80 ? "yes" : "no");
    renderBanner();
    renderChecklist();
  }

  // ------------------------------------------------------------------ start
  /** What the page has cost since it opened (for a benchmark: read it over CDP). */
  live.cost = () => ({
    draws: live.draws,
    plotDraws: live.plotDraws.slice(),
    cameraDraws: live.cameraDraws,
    cameraReceived: live.cameraReceived,
    framesShown: live.framesShown,
    messages: live.messages,
    points: live.series.t.length,
    footholds: live.footholds.length,
    cameraMode: live.cameraMode,
    hidden: live.hidden,
  });

  document.getElementById("trials-link").href = NaoLab.withToken("/trials");

  // for tests, benchmarks and debugging from the console
  window.naoLabLive = live;
  live.hidden = isHidden();
  setCameraMode(initialCameraMode());
  // a lost link changes what the page may claim (phase, safety): redraw them at once
  Safety.onLink(() => drawSoon("numbers"));
  markDirty("numbers", "plots", "camera");
  // the snapshot is decimated by the server to what the page plots
  Safety.connect(() => `/ws?max_points=${MAX_POINTS}&camera=${encodeURIComponent(cameraModeNow())}`, onMessage, onBinary);
})();
