/* nao-lab dashboard: the list of recorded trials (GET /api/trials). */
"use strict";

(() => {
  const { fmt, isNum } = NaoLab;
  document.getElementById("live-link").href = NaoLab.withToken("/");
  NaoLab.Safety.connectStatus(); // the E-STOP, on this page too

  const mm = (v, signed) => (isNum(v) ? `${fmt(v * 1000, 1, signed)} mm` : "--");

  function cell(row, content, cls) {
    const td = document.createElement("td");
    if (cls) td.className = cls;
    if (content instanceof Node) td.appendChild(content);
    else td.textContent = content;
    row.appendChild(td);
    return td;
  }

  function robotKind(trial) {
    if (trial.robot_kind) return trial.robot_kind;
    if (trial.robot && typeof trial.robot === "object") return trial.robot.kind;
    return { kinematic: "mock", mujoco: "simulation", naoqi: "real" }[trial.robot] || null;
  }

  function render(trials) {
    const body = document.getElementById("trials-body");
    body.innerHTML = "";
    document.getElementById("trials-count").textContent =
      `${trials.length} recorded trial${trials.length === 1 ? "" : "s"}`;
    if (!trials.length) {
      const row = document.createElement("tr");
      cell(row, "no trial recorded yet: run nao-lab run-trial", "empty").colSpan = 8;
      body.appendChild(row);
      return;
    }
    for (const trial of trials) {
      const row = document.createElement("tr");
      row.dataset.name = trial.name;
      const link = document.createElement("a");
      link.href = NaoLab.withToken(`/trials/${encodeURIComponent(trial.name)}`);
      link.textContent = trial.name;
      cell(row, link);
      cell(row, trial.date || "--");
      const kind = robotKind(trial);
      const robotName = trial.robot && typeof trial.robot === "object" ? trial.robot.backend : trial.robot;
      const tag = document.createElement("span");
      tag.className = "kind-tag";
      if (kind) tag.dataset.kind = kind;
      tag.textContent = robotName ? `${robotName}${kind ? ` (${kind})` : ""}` : "--";
      cell(row, tag);
      cell(row, trial.mode || (trial.open_loop === true ? "open loop" : trial.open_loop === false ? "closed loop" : "--"));
      cell(row, mm(trial.rms_x_error_m), "num-cell");
      cell(row, mm(trial.final_x_error_m, true), "num-cell");
      cell(row, isNum(trial.steps) ? String(trial.steps) : "--", "num-cell");
      cell(row, trial.abort_reason || "none", trial.abort_reason ? "aborted" : "");
      body.appendChild(row);
    }
  }

  NaoLab.getJSON("/api/trials")
    .then((trials) => render(Array.isArray(trials) ? trials : trials.trials || []))
    .catch((error) => {
      document.getElementById("trials-count").textContent = `could not load the trials: ${error.message}`;
      document.getElementById("trials-body").innerHTML = "";
    });
})();
