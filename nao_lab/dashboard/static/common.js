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

  /** Set an element's attribute (or, for a boolean, add or remove it), only when it changes:
   * a browser restyles, and so redraws, an element whose attribute is written, even with
   * the value it had (the status runs ten times a second beside the trial). */
  const attr = (el, name, value) => {
    if (!el) return el;
    if (typeof value === "boolean" && !name.startsWith("aria-") && !name.startsWith("data-")) {
      if (el.hasAttribute(name) !== value) el.toggleAttribute(name, value);
    } else if (el.getAttribute(name) !== String(value)) {
      el.setAttribute(name, String(value));
    }
    return el;
  };

  const KIND_LABEL = { mock: "MOCK ROBOT", simulation: "SIMULATION", emulator: "EMULATOR", real: "REAL ROBOT" };

  // ------------------------------------------------------------------ overlays
  const COLORS = {
    marker: "#facc15",
    left: "#38bdf8",
    right: "#f472b6",
    base: "#22c55e",
    path: "#f8fafc",
  };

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
    const size = Math.max(10, 18 * m.ratio);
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
   * Draw what vision saw over the image on `ctx`: marker outlines with ids, foot tags (left /
   * right colours) with ids, the estimated base (base_px) and the path (path_px).
   * m: {scale, ox, oy} maps image pixels to the context's, ratio scales line widths and type.
   * Returns how many items it drew.
   */
  function drawOverlay(ctx, m, detections, pathPx) {
    let drawn = 0;
    const lw = Math.max(1.5, 3 * m.ratio);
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
      drawn++;
    }
    if (!detections) return drawn;
    for (const marker of detections.markers || []) {
      if (!marker.corners_px || marker.corners_px.length < 3) continue;
      ctx.strokeStyle = COLORS.marker;
      ctx.lineWidth = lw;
      polygon(ctx, m, marker.corners_px);
      ctx.stroke();
      const [u, v] = centre(marker.corners_px);
      label(ctx, m, String(marker.id), m.ox + u * m.scale, m.oy + v * m.scale, COLORS.marker);
      drawn++;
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
      drawn++;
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
      drawn++;
    }
    return drawn;
  }

  /**
   * A camera view: one canvas at the image's own resolution (CSS scales it to its box), the
   * image drawn first, the overlay over it. One canvas, so one bitmap per frame for the
   * browser to composite. `box` gets data-frame-index (the frame drawn) and data-overlay-items.
   */
  class CameraView {
    constructor(canvas, box) {
      this.canvas = canvas;
      this.box = box;
      this.image = null; // the last ImageBitmap (or decoded Image)
      this.detections = null;
      this.path = null;
      this.size = null; // [w, h] of the camera's images: the overlay's pixel coordinates
      this.index = null;
      // the canvas's width on screen [CSS px], kept by a ResizeObserver: read from the layout
      // at each frame it forced the page's layout in the middle of drawing
      this.shownWidth = canvas.clientWidth || 0;
      if (window.ResizeObserver) {
        new ResizeObserver((entries) => {
          this.shownWidth = entries[entries.length - 1].contentRect.width;
        }).observe(canvas);
      }
    }

    /** The canvas's width on screen [CSS px]. */
    shown() {
      return window.ResizeObserver ? this.shownWidth : this.canvas.clientWidth || 0;
    }

    /** The width to decode a frame at: the canvas's on screen, never above the camera's. */
    drawWidth() {
      const shown = Math.round(this.shown() * (window.devicePixelRatio || 1));
      if (!this.size || !this.size[0] || shown < 16) return null;
      return Math.min(this.size[0], Math.max(320, shown));
    }

    setImage(image, index) {
      if (this.image && this.image !== image && this.image.close) this.image.close();
      this.image = image;
      this.index = index;
      const w = image.displayWidth || image.width; // a VideoFrame (ImageDecoder) or an ImageBitmap
      const h = image.displayHeight || image.height;
      if (this.canvas.width !== w || this.canvas.height !== h) {
        this.canvas.width = w;
        this.canvas.height = h;
        const [aw, ah] = this.size && this.size[0] && this.size[1] ? this.size : [w, h];
        this.box.style.aspectRatio = `${aw} / ${ah}`;
      }
    }

    /** Show no image (the camera turned off): the box's empty text shows instead. */
    clear() {
      if (this.image && this.image.close) this.image.close();
      this.image = null;
      this.index = null;
      const ctx = this.canvas.getContext("2d");
      ctx.clearRect(0, 0, this.canvas.width, this.canvas.height);
      delete this.box.dataset.frameIndex;
      delete this.box.dataset.overlayItems;
      this.box.classList.remove("has-frame");
    }

    draw() {
      if (!this.image) return;
      const ctx = this.canvas.getContext("2d");
      const w = this.canvas.width;
      const h = this.canvas.height;
      ctx.drawImage(this.image, 0, 0, w, h);
      // what is on the canvas now (a test, or a curious operator, reads it from the page)
      this.box.dataset.frameIndex = String(this.index);
      if (!this.box.classList.contains("has-frame")) this.box.classList.add("has-frame"); // a write restyles
      const [iw, ih] = this.size && this.size[0] && this.size[1] ? this.size : [w, h];
      const shown = this.shown() || w;
      const m = { scale: Math.min(w / iw, h / ih), ox: 0, oy: 0, ratio: Math.max(0.5, w / shown) };
      this.box.dataset.overlayItems = String(drawOverlay(ctx, m, this.detections, this.path));
    }
  }

  /**
   * A JPEG decoded off the main thread where the browser can. `data`: the JPEG's bytes (a
   * Uint8Array) or a Blob. Bytes go to WebCodecs' ImageDecoder as they are: a Blob is
   * registered with the browser process and streamed back to the renderer to be decoded,
   * which cost a 1080p page more than the decoding (about 2 % of a core at 10 frames a
   * second). Elsewhere createImageBitmap, scaled to `width` pixels (aspect kept) when given.
   */
  async function decodeImage(data, width) {
    if (data instanceof Uint8Array && window.ImageDecoder) {
      const decoder = new ImageDecoder({ data, type: "image/jpeg" });
      try {
        return (await decoder.decode()).image; // a VideoFrame: the caller closes it
      } finally {
        decoder.close();
      }
    }
    const blob = data instanceof Uint8Array ? new Blob([data], { type: "image/jpeg" }) : data;
    if (window.createImageBitmap) {
      if (width) return createImageBitmap(blob, { resizeWidth: width, resizeQuality: "medium" });
      return createImageBitmap(blob);
    }
    const url = URL.createObjectURL(blob);
    try {
      const image = new Image();
      image.src = url;
      await image.decode();
      return image;
    } finally {
      setTimeout(() => URL.revokeObjectURL(url), 1000);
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

  /**
   * Whether each of `elements` is in the window now: a function of an element, true while any
   * of it shows (and always where the browser has no IntersectionObserver). `onShown` is
   * called when one comes into view, so that what was not drawn off screen is drawn then.
   */
  function watchOnScreen(elements, onShown) {
    if (!window.IntersectionObserver) return () => true;
    const shown = new Map(elements.map((el) => [el, true])); // until the first report
    const observer = new IntersectionObserver((entries) => {
      let appeared = false;
      for (const entry of entries) {
        appeared = appeared || (entry.isIntersecting && !shown.get(entry.target));
        shown.set(entry.target, entry.isIntersecting);
      }
      if (appeared) onShown();
    });
    for (const el of elements) observer.observe(el);
    return (el) => shown.get(el) !== false;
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
    attr, drawOverlay, CameraView, decodeImage, makePlot, pointSeries, watchOnScreen, cursorLinePlugin, footholdData, footholdSeries, throttled,
  };
})();
