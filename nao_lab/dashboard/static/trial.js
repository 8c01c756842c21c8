/* nao-lab dashboard: one recorded trial. Its plots from the log, its camera frames on a time
 * slider with the overlays, and a cursor line on the plots at the frame's time. */
"use strict";

(() => {
  const { fmt, isNum, text } = NaoLab;
  const name = decodeURIComponent(location.pathname.replace(/\/+$/, "").split("/").pop() || "");
  const base = `/api/trials/${encodeURIComponent(name)}`;
  document.getElementById("trials-link").href = NaoLab.withToken("/trials");
  document.getElementById("live-link").href = NaoLab.withToken("/");
  NaoLab.Safety.connectStatus(); // the E-STOP, on this page too
  text("trial-name", name);
  document.title = `nao-lab · ${name}`;

  const view = { series: null, frames: [], t0_ns: null, cursorT: null, path: null };

  // ------------------------------------------------------------------ plots
  const cursor = () => NaoLab.cursorLinePlugin(() => view.cursorT);
  const plotX = NaoLab.makePlot(document.getElementById("plot-x"), {
    xLabel: "t [s]", yLabel: "x [m]", plugins: [cursor()],
    series: [{ label: "x_b", stroke: "#22c55e" }, { label: "x_d(t)", stroke: "#f8fafc", dash: [10, 6], width: 2 }],
  });
  const plotErr = NaoLab.makePlot(document.getElementById("plot-err"), {
    xLabel: "t [s]", yLabel: "error [mm]", plugins: [cursor()],
    series: [{ label: "x_b − x_d [mm]", stroke: "#facc15" }],
  });
  const plotY = NaoLab.makePlot(document.getElementById("plot-y"), {
    xLabel: "t [s]", yLabel: "y [m]", plugins: [cursor()],
    series: [{ label: "y_b", stroke: "#38bdf8" }, { label: "y_d", stroke: "#f8fafc", dash: [10, 6], width: 2 }],
  });
  const plotFeet = NaoLab.makePlot(document.getElementById("plot-feet"), {
    xLabel: "x [m]", yLabel: "y [m]", series: NaoLab.footholdSeries(),
  });
  const timePlots = [plotX, plotErr, plotY];

  function showMetrics(metrics, info) {
    const box = document.getElementById("metrics");
    const mm = (v, signed) => (isNum(v) ? fmt(v * 1000, 1, signed) : "--");
    const items = [
      ["rms x error", mm(metrics.rms_x_error_m), "mm"],
      ["final x error", mm(metrics.final_x_error_m, true), "mm"],
      ["max |x error|", mm(metrics.max_abs_x_error_m), "mm"],
      ["rms y error", mm(metrics.rms_y_error_m), "mm"],
      ["steps", isNum(metrics.steps) ? String(metrics.steps) : "--", ""],
      ["duration", fmt(metrics.duration_s, 1), "s"],
      ["frames processed", isNum(metrics.frames_captured) && metrics.frames_captured > 0
        ? fmt((100 * metrics.frames_processed) / metrics.frames_captured, 0) : "--", "%"],
      ["overruns", isNum(metrics.overruns) ? String(metrics.overruns) : "--", ""],
      ["abort", metrics.abort_reason || "none", metrics.abort_message || ""],
    ];
    box.innerHTML = "";
    for (const [label, value, unit] of items) {
      const div = document.createElement("div");
      div.className = "num";
      div.innerHTML = '<div class="label"></div><div class="big"></div><div class="unit"></div>';
      div.children[0].textContent = label;
      div.children[1].textContent = value;
      div.children[2].textContent = unit;
      if (label === "abort" && metrics.abort_reason) div.children[1].dataset.ok = "no";
      box.appendChild(div);
    }
    const robot = info.robot || metrics.robot;
    const kind = (robot && robot.kind) || info.robot_kind || metrics.robot_kind
      || { kinematic: "mock", mujoco: "simulation", naoqi: "real" }[typeof robot === "string" ? robot : robot && robot.backend];
    const banner = document.getElementById("banner");
    banner.dataset.kind = kind || "none";
    text("robot-kind", (kind && NaoLab.KIND_LABEL[kind]) || "TRIAL");
    const mode = metrics.mode || (metrics.open_loop === true ? "open loop" : metrics.open_loop === false ? "closed loop" : null);
    const robotName = typeof robot === "string" ? robot : robot && robot.backend;
    text("trial-name", [name, robotName, mode].filter(Boolean).join(" · "));
  }

  // ------------------------------------------------------------------ frames
  const cameraBox = document.getElementById("camera");
  const cameraView = new NaoLab.CameraView(document.getElementById("camera-picture"), cameraBox);
  const slider = document.getElementById("slider");
  let loading = null;
  let wanted = null;
  let shown = null;

  function frameTime(frame) {
    if (!frame) return null;
    if (isNum(frame.t_s)) return frame.t_s;
    if (isNum(frame.stamp_ns) && isNum(view.t0_ns)) return (frame.stamp_ns - view.t0_ns) / 1e9;
    return null;
  }

  function valueAt(t) {
    const s = view.series;
    if (!s || !s.t_s || !s.t_s.length || !isNum(t)) return null;
    let lo = 0;
    let hi = s.t_s.length - 1;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (s.t_s[mid] < t) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  function showFrame(position) {
    const frame = view.frames[position];
    if (!frame) return;
    wanted = position;
    const t = frameTime(frame);
    view.cursorT = t;
    text("frame-time", fmt(t, 2));
    timePlots.forEach((p) => p.redraw(false, false));
    const k = valueAt(t);
    const s = view.series;
    if (k !== null) {
      text("frame-values", `t = ${fmt(s.t_s[k], 2)} s · x_b ${fmt(s.x_b_m[k], 3, true)} m · x_d ${fmt(s.x_d_m[k], 3, true)} m`
        + ` · error ${fmt(s.error_m[k] * 1000, 1, true)} mm · y_b ${fmt(s.y_b_m[k], 3, true)} m`);
    }
    text("camera-info", `frame ${frame.index} (${position + 1} of ${view.frames.length})`);
    load();
  }

  async function load() {
    if (loading !== null || wanted === null || wanted === shown) return;
    loading = wanted;
    const frame = view.frames[loading];
    const position = loading;
    try {
      const [image, dets] = await Promise.all([
        fetch(`${base}/frames/${encodeURIComponent(frame.index)}.jpg`, { headers: NaoLab.headers() }).then((response) => {
          if (!response.ok) throw new Error(`HTTP ${response.status}`);
          return response.blob();
        }).then(NaoLab.decodeImage),
        NaoLab.getJSON(`${base}/frames/${encodeURIComponent(frame.index)}/detections`).catch(() => null),
      ]);
      // the answer is {index, stamp_ns, offset_ms, detections}; a bare detections message is taken too
      cameraView.detections = dets && !dets.markers ? dets.detections || null : dets;
      cameraView.path = view.path;
      cameraView.setImage(image, frame.index);
      cameraView.draw();
      shown = position;
    } catch (error) {
      text("camera-info", `frame ${frame.index}: could not load (${error.message})`);
    } finally {
      loading = null;
      if (wanted !== shown) load();
    }
  }

  window.addEventListener("resize", () => cameraView.draw());

  slider.addEventListener("input", () => showFrame(Number(slider.value)));

  let playing = null;
  document.getElementById("play").addEventListener("click", (event) => {
    if (playing) {
      clearInterval(playing);
      playing = null;
      event.target.textContent = "play";
      return;
    }
    event.target.textContent = "pause";
    playing = setInterval(() => {
      const next = (Number(slider.value) + 1) % Math.max(1, view.frames.length);
      slider.value = String(next);
      showFrame(next);
    }, 100);
  });

  // ------------------------------------------------------------------ load the trial
  async function main() {
    let info;
    try {
      info = await NaoLab.getJSON(base);
    } catch (error) {
      text("trial-name", `${name}: ${error.message}`);
      return;
    }
    // the listing row's fields, overridden by the summary's metrics where there is one
    const metrics = Object.assign({}, info, info.metrics || {});
    const s = info.series || {};
    view.series = s;
    view.path = info.path_px || (info.trial && info.trial.path_px) || metrics.path_px || null;
    const start = [info.start_ns, info.t0_ns, metrics.start_ns, metrics.t0_ns, s.t0_ns].find(isNum);
    view.t0_ns = isNum(start) ? start : null;
    showMetrics(metrics, info);
    const t = s.t_s || [];
    const errMm = (s.error_m || []).map((e) => (isNum(e) ? e * 1000 : null));
    plotX.setData([t, s.x_b_m || [], s.x_d_m || []]);
    plotErr.setData([t, errMm]);
    plotY.setData([t, s.y_b_m || [], s.y_d_m || []]);
    plotFeet.setData(NaoLab.footholdData(s.x_d_m || [], s.y_d_m || [], info.footholds || []));

    let frames = [];
    try {
      frames = await NaoLab.getJSON(`${base}/frames`);
      if (!Array.isArray(frames)) frames = frames.frames || [];
    } catch (error) {
      frames = [];
    }
    view.frames = frames;
    if (!isNum(view.t0_ns) && frames.length && isNum(frames[0].stamp_ns)) {
      // no start time in the answer: the first frame is taken as t = 0
      view.t0_ns = frames[0].stamp_ns;
    }
    if (!frames.length) {
      text("camera-info", "no camera frame in this log");
      return;
    }
    slider.max = String(frames.length - 1);
    slider.value = "0";
    showFrame(0);
  }

  window.naoLabTrial = view;
  main();
})();
