/* nao-lab dashboard: what the live page and the trial pages share.
 * Every URL is same-origin; plots are uPlot (static/vendor/uplot). */
"use strict";

const NaoLab = (() => {
  const params = new URLSearchParams(location.search);
  const token = params.get("token");

  /** Headers for the API: the page's ?token=... travels as X-Nao-Lab-Token. */
  function headers(extra) {
    const h = Object.assign({}, extra || {});
    if (token) h["X-Nao-Lab-Token"] = token;
    return h;
  }

  /** A same-origin URL with the page's token kept (for links to other pages). */
  function withToken(path) {
    if (!token) return path;
    return path + (path.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token);
  }

  async function getJSON(path) {
    const response = await fetch(path, { headers: headers(), cache: "no-store" });
    if (!response.ok) throw new Error(`${path}: HTTP ${response.status}`);
    return response.json();
  }

  const isNum = (v) => typeof v === "number" && Number.isFinite(v);

  /** A number with `digits` decimals and an explicit sign if `signed`; "--" when missing. */
  function fmt(v, digits, signed) {
    if (!isNum(v)) return "--";
    const s = v.toFixed(digits);
    return signed && v >= 0 ? "+" + s : s;
  }

  const text = (id, value) => {
    const el = document.getElementById(id);
    if (el && el.textContent !== String(value)) el.textContent = value;
    return el;
  };

  const KIND_LABEL = { mock: "MOCK ROBOT", simulation: "SIMULATION", real: "REAL ROBOT" };

  // ------------------------------------------------------------------ overlays
  const COLORS = {
    marker: "#facc15",
    left: "#38bdf8",
    right: "#f472b6",
    base: "#22c55e",
    path: "#f8fafc",
  };

  /** Fit the canvas to its box (device pixels) and return the image->canvas mapping. */
  function fitCanvas(canvas, imageWidth, imageHeight) {
    const ratio = window.devicePixelRatio || 1;
    const box = canvas.getBoundingClientRect();
    const w = Math.max(1, Math.round(box.width * ratio));
    const h = Math.max(1, Math.round(box.height * ratio));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
    }
    const iw = imageWidth || w;
    const ih = imageHeight || h;
    const scale = Math.min(w / iw, h / ih); // as object-fit: contain
    return { scale, ox: (w - iw * scale) / 2, oy: (h - ih * scale) / 2, ratio };
  }

  function polygon(ctx, m, corners) {
    ctx.beginPath();
    corners.forEach(([u, v], i) => {
      const x = m.ox + u * m.scale;
      const y = m.oy + v * m.scale;
      if (i === 0) ctx.moveTo(x, y);
      else ctx.lineTo(x, y);
    });
    ctx.closePath();
  }

  function centre(corners) {
    let u = 0, v = 0;
    corners.forEach(([a, b]) => { u += a; v += b; });
    return [u / corners.length, v / corners.length];
  }

  function label(ctx, m, text, x, y, color) {
    const size = Math.max(14, 18 * m.ratio);
    ctx.font = `bold ${size}px "DejaVu Sans", Arial, sans-serif`;
    ctx.textAlign = "center";
    ctx.textBaseline = "middle";
    const w = ctx.measureText(text).width + 10 * m.ratio;
    ctx.fillStyle = "rgba(0, 0, 0, 0.75)";
    ctx.fillRect(x - w / 2, y - size * 0.7, w, size * 1.4);
    ctx.fillStyle = color;
    ctx.fillText(text, x, y);
  }

  /**
   * Draw what vision saw onto `canvas` (over an image of imageWidth x imageHeight px):
   * marker outlines with ids, foot tags (left / right colours) with ids, the estimated base
   * (base_px) and the path (path_px).
   */
  function drawOverlay(canvas, imageWidth, imageHeight, detections, pathPx) {
    const ctx = canvas.getContext("2d");
    const m = fitCanvas(canvas, imageWidth, imageHeight);
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const lw = Math.max(2, 3 * m.ratio);
    if (Array.isArray(pathPx) && pathPx.length > 1) {
      ctx.save();
      ctx.strokeStyle = COLORS.path;
      ctx.globalAlpha = 0.85;
      ctx.lineWidth = lw;
      ctx.setLineDash([12 * m.ratio, 8 * m.ratio]);
      ctx.beginPath();
      pathPx.forEach(([u, v], i) => {
        const x = m.ox + u * m.scale;
        const y = m.oy + v * m.scale;
        if (i === 0) ctx.moveTo(x, y);
        else ctx.lineTo(x, y);
      });
      ctx.stroke();
      ctx.restore();
    }
    if (!detections) return;
    for (const marker of detections.markers || []) {
      if (!marker.corners_px || marker.corners_px.length < 3) continue;
      ctx.strokeStyle = COLORS.marker;
      ctx.lineWidth = lw;
      polygon(ctx, m, marker.corners_px);
      ctx.stroke();
      const [u, v] = centre(marker.corners_px);
      label(ctx, m, String(marker.id), m.ox + u * m.scale, m.oy + v * m.scale, COLORS.marker);
    }
    for (const foot of detections.feet || []) {
      if (!foot.corners_px || foot.corners_px.length < 3) continue;
      const color = foot.side === "left" ? COLORS.left : COLORS.right;
      ctx.save();
      ctx.strokeStyle = color;
      ctx.fillStyle = color;
      ctx.lineWidth = lw * 1.3;
      polygon(ctx, m, foot.corners_px);
      ctx.globalAlpha = 0.25;
      ctx.fill();
      ctx.globalAlpha = 1;
      ctx.stroke();
      ctx.restore();
      const [u, v] = centre(foot.corners_px);
      const side = foot.side === "left" ? "L" : foot.side === "right" ? "R" : "?";
      label(ctx, m, `${side} ${foot.id}`, m.ox + u * m.scale, m.oy + v * m.scale - 26 * m.ratio, color);
    }
    if (Array.isArray(detections.base_px)) {
      const x = m.ox + detections.base_px[0] * m.scale;
      const y = m.oy + detections.base_px[1] * m.scale;
      const r = 11 * m.ratio;
      ctx.save();
      ctx.strokeStyle = "#000";
      ctx.lineWidth = lw + 3 * m.ratio;
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.strokeStyle = COLORS.base;
      ctx.lineWidth = lw;
      ctx.beginPath();
      ctx.arc(x, y, r, 0, 2 * Math.PI);
      ctx.moveTo(x - 2 * r, y);
      ctx.lineTo(x + 2 * r, y);
      ctx.moveTo(x, y - 2 * r);
      ctx.lineTo(x, y + 2 * r);
      ctx.stroke();
      ctx.restore();
      label(ctx, m, "p_b", x, y + 2.8 * r, COLORS.base);
    }
  }

  // ------------------------------------------------------------------ plots
  const AXIS = {
    stroke: "#cbd5e1",
    font: '15px "DejaVu Sans", Arial, sans-serif',
    labelFont: 'bold 15px "DejaVu Sans", Arial, sans-serif',
    grid: { stroke: "#2c333d", width: 1 },
    ticks: { stroke: "#2c333d", width: 1 },
  };

  /** A vertical line at `getX()` (in x units; null draws none), e.g. a frame's time. */
  function cursorLinePlugin(getX) {
    return {
      hooks: {
        draw: [
          (u) => {
            const x = getX();
            if (!isNum(x)) return;
            const px = u.valToPos(x, "x", true);
            if (px < u.bbox.left || px > u.bbox.left + u.bbox.width) return;
            const ctx = u.ctx;
            ctx.save();
            ctx.setLineDash([]);
            ctx.strokeStyle = "#facc15";
            ctx.lineWidth = 3 * (window.devicePixelRatio || 1);
            ctx.beginPath();
            ctx.moveTo(px, u.bbox.top);
            ctx.lineTo(px, u.bbox.top + u.bbox.height);
            ctx.stroke();
            ctx.restore();
          },
        ],
      },
    };
  }

  /**
   * A uPlot in `el`, sized to its box and following it.
   * series: [{label, stroke, width, dash, points, paths}] (the x series is added here).
   */
  function makePlot(el, { series, xLabel, yLabel, height, plugins, xRange, yRange, legend }) {
    const width = Math.max(200, Math.floor(el.clientWidth || 400));
    const opts = {
      width,
      height: height || 240,
      pxAlign: 0,
      scales: {
        x: { time: false, range: xRange },
        y: { range: yRange },
      },
      legend: { show: legend !== false, live: false },
      cursor: { drag: { x: false, y: false }, points: { show: false } },
      axes: [
        Object.assign({}, AXIS, { label: xLabel, labelSize: 24 }),
        Object.assign({}, AXIS, { label: yLabel, labelSize: 24, size: 64 }),
      ],
      series: [{ label: xLabel || "x" }].concat(
        series.map((s) => Object.assign({ width: 3, spanGaps: true, points: { show: false } }, s)),
      ),
      plugins: plugins || [],
    };
    const empty = [[]].concat(series.map(() => []));
    const plot = new uPlot(opts, empty, el);
    if (window.ResizeObserver) {
      let last = width;
      new ResizeObserver(() => {
        const w = Math.max(200, Math.floor(el.clientWidth));
        if (Math.abs(w - last) > 2) {
          last = w;
          plot.setSize({ width: w, height: opts.height });
        }
      }).observe(el);
    }
    return plot;
  }

  /** Point-only series (footholds). */
  function pointSeries(label, stroke, size) {
    return {
      label,
      stroke,
      fill: stroke,
      width: 0,
      paths: () => null,
      points: { show: true, size: size || 12, stroke, fill: stroke, width: 2 },
    };
  }

  /**
   * The x-y plot's aligned data: the path (x_d, y_d), the left and right footholds and their
   * planned y, merged on one sorted x axis (null where a series has no point).
   */
  function footholdData(pathX, pathY, footholds) {
    const rows = [];
    for (let i = 0; i < pathX.length; i++) {
      if (isNum(pathX[i]) && isNum(pathY[i])) rows.push([pathX[i], pathY[i], null, null, null]);
    }
    for (const f of footholds) {
      if (!isNum(f.x_m) || !isNum(f.y_m)) continue;
      rows.push([f.x_m, null, f.side === "left" ? f.y_m : null, f.side === "left" ? null : f.y_m,
        isNum(f.planned_y_m) ? f.planned_y_m : null]);
    }
    rows.sort((a, b) => a[0] - b[0]);
    const data = [[], [], [], [], []];
    for (const row of rows) for (let k = 0; k < 5; k++) data[k].push(row[k]);
    return data;
  }

  function footholdSeries() {
    return [
      { label: "path (x_d, y_d)", stroke: "#f8fafc", width: 2, dash: [10, 6] },
      pointSeries("left foot", COLORS.left, 14),
      pointSeries("right foot", COLORS.right, 14),
      pointSeries("planned y", "#94a3b8", 7),
    ];
  }

  /** Throttle `fn` to one call per animation frame (at most every `minMs`). */
  function throttled(fn, minMs) {
    let pending = false;
    let last = 0;
    return () => {
      if (pending) return;
      pending = true;
      const wait = Math.max(0, (minMs || 0) - (performance.now() - last));
      setTimeout(() => requestAnimationFrame(() => {
        pending = false;
        last = performance.now();
        fn();
      }), wait);
    };
  }

  return {
    token, headers, withToken, getJSON, isNum, fmt, text, KIND_LABEL, COLORS,
    drawOverlay, makePlot, pointSeries, cursorLinePlugin, footholdData, footholdSeries, throttled,
  };
})();
