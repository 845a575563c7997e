// rigbus dashboard: frames from /ws (gateway/telemetry/dashboard.py) -> tiles, badges, uPlot strip charts.
// Read-only: nothing is ever sent to the server.
"use strict";

(function () {
  const KEEP_S = 660;  // longest window (10 min) plus slack
  const $ = (id) => document.getElementById(id);
  const state = { columns: [], cols: {}, lastFrame: null, frames: 0, serverOffsetS: 0, ws: null };

  // --- strip charts -----------------------------------------------------------------------
  const CHARTS = {
    wob: { el: "chart-wob", title: "WOB [kg]", series: [
      ["wob_kg", "WOB raw", "#9ca3af", 1], ["wob_filt_kg", "WOB filtered", "#2563eb", 2],
      ["wob0_kg", "WOB0", "#dc2626", 2], ["wob_sp_kg", "setpoint", "#65a30d", 1.5, [6, 4]]] },
    rop: { el: "chart-rop", title: "ROP [m/h]", series: [
      ["rop_block_m_h", "ROP (block, 1 s)", "#9ca3af", 1], ["rop_m_h", "ROP (controller)", "#2563eb", 2]] },
    torque: { el: "chart-torque", title: "Torque [N·m]", series: [
      ["torque_nm", "torque", "#f59e0b", 1], ["torque_filt_nm", "torque filtered", "#92400e", 2],
      ["torque_limit_nm", "limit", "#111827", 1.5, [6, 4]]] },
    rpm: { el: "chart-rpm", title: "RPM [rpm]", series: [
      ["rpm", "RPM", "#0891b2", 1.5], ["rpm0", "RPM0", "#dc2626", 2], ["rpm_sp", "setpoint", "#65a30d", 1.5, [6, 4]]] },
    block: { el: "chart-block", title: "Block position [m] (down +)", series: [
      ["block_pos_m", "block position", "#7c3aed", 2]] },
  };
  const charts = {};

  // Axis labels: wall-clock time of day (the date is not needed on a strip chart), and enough
  // decimals to tell adjacent ticks apart (a block position moves by tenths of a mm).
  function clock(v) {
    const d = new Date(v * 1000);
    return [d.getHours(), d.getMinutes(), d.getSeconds()].map((x) => String(x).padStart(2, "0")).join(":");
  }
  function tick(vals) {
    const step = vals.length > 1 ? Math.abs(vals[1] - vals[0]) : 1;
    const digits = step > 0 ? Math.min(6, Math.max(0, Math.ceil(-Math.log10(step)))) : 0;
    return (v) => (v == null ? "" : v.toFixed(digits));
  }

  function chartWidth(el) { return Math.max(300, el.clientWidth - 10); }

  function makeChart(name) {
    const spec = CHARTS[name];
    const el = $(spec.el);
    const opts = {
      title: spec.title, width: chartWidth(el), height: name === "block" ? 180 : 200,
      scales: { x: { time: true } },
      series: [{}].concat(spec.series.map(([, label, stroke, width, dash]) =>
        ({ label, stroke, width, dash, spanGaps: false, points: { show: false } }))),
      axes: [
        { stroke: "#6b7280", grid: { stroke: "#eef0f3" }, space: 90, values: (u, vals) => vals.map(clock) },
        { stroke: "#6b7280", grid: { stroke: "#eef0f3" }, size: 60, values: (u, vals) => vals.map(tick(vals)) },
      ],
      legend: { live: false },
      cursor: { drag: { x: false, y: false } },
    };
    charts[name] = new uPlot(opts, [[]].concat(spec.series.map(() => [])), el);
  }

  function ensureCols(columns) {
    if (state.columns.join() === columns.join()) return;
    state.columns = columns;
    state.cols = {};
    for (const c of columns) state.cols[c] = [];
  }

  function appendRows(rows) {
    const names = state.columns;
    for (const row of rows) for (let i = 0; i < names.length; i++) state.cols[names[i]].push(row[i]);
    const ts = state.cols.ts || [];
    if (!ts.length) return;
    const cutoff = ts[ts.length - 1] - KEEP_S;
    let drop = 0;
    while (drop < ts.length && ts[drop] < cutoff) drop++;
    if (drop > 0) for (const c of names) state.cols[c].splice(0, drop);
  }

  function redrawCharts(nowS, measStale) {
    const windowS = Number($("window").value);
    for (const [name, spec] of Object.entries(CHARTS)) {
      const chart = charts[name];
      const data = [state.cols.ts || []].concat(spec.series.map(([col]) => state.cols[col] || []));
      chart.setData(data, false);
      chart.setScale("x", { min: nowS - windowS, max: nowS });
      const hasData = (state.cols.ts || []).some((t) => t >= nowS - windowS);
      $(spec.el).classList.toggle("nodata", !hasData);
      $(spec.el).querySelector(".nodata-overlay").textContent = measStale ? "no data" : "";
    }
  }

  // --- tiles and badges -------------------------------------------------------------------
  function fmt(v, digits) {
    return typeof v === "number" && isFinite(v) ? v.toFixed(digits) : "-";
  }
  function setText(id, text) { const el = $(id); if (el.textContent !== text) el.textContent = text; }

  const GW_CLASS = { ACTIVE: "good", IDLE: "idle", SAFE_STOP: "warn", ESTOP: "bad", LINK_LOST: "bad" };

  function chips(id, items) {
    const el = $(id);
    el.replaceChildren(...items.map(([text, cls, title]) => {
      const c = document.createElement("span");
      c.className = "chip " + (cls || "");
      c.textContent = text;
      if (title) c.title = title;
      return c;
    }));
  }

  function render(frame) {
    const keys = frame.keys || {};
    const meas = keys.meas, gw = keys["state/gateway"], ctl = keys["state/controller"];
    const m = meas ? meas.latest : {}, g = gw ? gw.latest : {}, c = ctl ? ctl.latest : {};
    const measStale = !meas || meas.stale;
    setText("rig-id", frame.rig_id); setText("rig-id-2", frame.rig_id);

    // Data status: honest about silence.
    const ds = $("data-status");
    if (!meas) { ds.textContent = "no data yet"; ds.className = "status nodata"; }
    else if (meas.stale) { ds.textContent = "no meas for " + fmt(meas.age_s, 0) + " s"; ds.className = "status bad"; }
    else { ds.textContent = "live · meas " + fmt(meas.rate_hz, 0) + " Hz"; ds.className = "status good"; }

    for (const tile of document.querySelectorAll(".tile")) tile.classList.toggle("stale", measStale);
    const dash = (v, d) => (measStale ? "-" : fmt(v, d));
    setText("wob-value", dash(m.wob_kg, 1)); setText("wob-filt-value", dash(m.wob_filt_kg, 1));
    setText("wob0-value", fmt(c.wob0_kg, 1)); setText("wob-sp-value", fmt(c.wob_sp_kg ?? g.wob_setpoint_kg, 1));
    const last = (col) => { const a = state.cols[col] || []; return a.length ? a[a.length - 1] : null; };
    setText("rop-value", fmt(c.rop_m_h, 2)); setText("rop-block-value", dash(last("rop_block_m_h"), 2));
    setText("torque-value", dash(m.torque_nm, 2)); setText("torque-limit-value", fmt(c.torque_limit_nm, 2));
    setText("rpm-value", dash(m.rpm, 0)); setText("rpm0-value", fmt(c.rpm0, 0));
    setText("block-value", dash(m.block_pos_m, 3)); setText("depth-value", fmt(c.depth_m, 3));
    setText("rigtime-value", dash(m.t, 1)); setText("meas-rate", meas ? fmt(meas.rate_hz, 0) : "-");

    // Gateway badge: state/gateway, else the state echoed in meas; NO DATA when both are silent.
    const badge = $("gw-badge");
    let gwState = null, reasons = [];
    if (gw && !gw.stale) { gwState = g.state; reasons = g.reasons || []; }
    else if (!measStale && m.state) { gwState = m.state; }
    const badgeText = gwState || (gw ? "STALE" : "NO DATA");
    setText("gw-badge", badgeText);
    badge.className = "badge " + (gwState ? (GW_CLASS[gwState] || "warn") : "nodata");
    setText("gw-reasons", reasons.join(", "));

    const phase = $("ctl-phase");
    setText("ctl-phase", ctl ? (ctl.stale ? "STALE " : "") + String(c.phase || "?").toUpperCase() : "NO DATA");
    phase.className = "badge " + (!ctl || ctl.stale ? "nodata" : "idle");
    setText("ctl-reason", c.reason || "");
    chips("ctl-flags", ["adapting", "predictive_active", "reactive_active", "apriori_active", "rop_limit_active"]
      .filter((f) => f in c).map((f) => [f.replace("_active", ""), c[f] ? "on" : ""]));

    chips("rig-flags", ["on_bottom", "estop", "stall", "upper_limit", "lower_limit", "target_depth"]
      .filter((f) => f in m).map((f) => [f.replace("_", " "), m[f] ? (f === "estop" || f === "stall" ? "bad" : "on") : ""]));
    const faults = [];
    if (m.hoist_fault) faults.push(["hoist fault 0x" + m.hoist_fault.toString(16), "bad"]);
    if (m.topdrive_fault) faults.push(["top drive fault 0x" + m.topdrive_fault.toString(16), "bad"]);
    chips("faults", faults.length ? faults : [["no drive faults", ""]]);

    const links = [];
    if (g.can) links.push(["CAN " + (g.can.link_up ? "up" : "DOWN"), g.can.link_up ? "good" : "bad", g.can.channel]);
    for (const [k, info] of Object.entries(keys)) {
      if (k.startsWith("cmd/")) continue;
      links.push([k + (info.stale ? " stale" : " " + fmt(info.rate_hz, 0) + " Hz"), info.stale ? "bad" : "good"]);
    }
    chips("links", links.length ? links : [["nothing heard on Zenoh", "bad"]]);
    const alive = Object.entries(frame.alive || {});
    chips("alive", alive.length ? alive.map(([n, a]) => [n + (a ? " alive" : " gone"), a ? "good" : "bad"])
      : [["no liveliness tokens", ""]]);

    const counters = $("counters");
    const entries = [];
    const walk = (obj, prefix) => {
      for (const [k, v] of Object.entries(obj || {})) {
        if (v && typeof v === "object") walk(v, prefix + k + ".");
        else entries.push([prefix + k, v]);
      }
    };
    walk(g.counters, "");
    counters.replaceChildren(...entries.map(([k, v]) => {
      const d = document.createElement("div");
      const a = document.createElement("span"); a.textContent = k;
      const b = document.createElement("span"); b.textContent = String(v);
      d.append(a, b);
      return d;
    }));
    setText("restarts", frame.restarts ? "rig time restarted " + frame.restarts + "× (gateway restart or replay loop)" : "");
    return measStale;
  }

  function onFrame(frame) {
    state.frames++;
    state.lastFrame = frame;
    state.serverOffsetS = frame.now_s - Date.now() / 1000;
    ensureCols(frame.columns);
    appendRows(frame.rows);
    const measStale = render(frame);
    redrawCharts(frame.now_s, measStale);
  }

  // --- connection -------------------------------------------------------------------------
  function connect() {
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    state.ws = ws;
    ws.onopen = () => { $("ws-status").textContent = "connected"; $("ws-status").className = "status good"; };
    ws.onmessage = (ev) => onFrame(JSON.parse(ev.data));
    ws.onclose = () => {
      $("ws-status").textContent = "disconnected: retrying";
      $("ws-status").className = "status bad";
      setTimeout(connect, 1000);
    };
  }

  window.addEventListener("resize", () => {
    for (const [name, chart] of Object.entries(charts)) {
      chart.setSize({ width: chartWidth($(CHARTS[name].el)), height: chart.height });
    }
  });
  $("window").addEventListener("change", () => {
    if (state.lastFrame) redrawCharts(Date.now() / 1000 + state.serverOffsetS, false);
  });

  for (const name of Object.keys(CHARTS)) makeChart(name);
  connect();
  // For scripts and tests (read-only inspection).
  window.rigbus = {
    charts, state,
    points: (name) => (charts[name] ? charts[name].data[0].length : 0),
  };
})();
