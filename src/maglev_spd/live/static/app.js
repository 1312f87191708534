// maglev-spd live display: one WebSocket, ~20 updates/s, uPlot strip charts.
"use strict";
const WINDOW_S = 5;            // strip-chart length [s]
// busSeen: every bus label shown, with the frames received then ([label, frames])
const state = { kind: null, points: [], rows: {}, chartPoint: null, lat: [], busSeen: [],
                ls: null, gap: null, speed: null, lsData: [[], [], [], []],
                gapData: {}, speedData: {} };
window.__maglev = state;       // read by the end-to-end test

const $ = (id) => document.getElementById(id);
const fmt = (v, nd) => (v === null || v === undefined) ? "—" : Number(v).toFixed(nd);

function plot(el, title, series, height) {
  const opts = { title, width: Math.min(window.innerWidth - 40, 1100), height: height || 200,
    scales: { x: { time: false } }, series: [{ label: "time since first frame [s]" }, ...series],
    axes: [{}, {}] };
  return new uPlot(opts, [[], ...series.map(() => [])], el);
}

function trim(data) {
  const t = data[0];
  if (!t.length) return;
  const t0 = t[t.length - 1] - WINDOW_S;
  let i = 0;
  while (i < t.length && t[i] < t0) i++;
  if (i) for (const a of data) a.splice(0, i);
}

function setup(hello) {
  state.kind = hello.kind;
  $("kind").textContent = hello.kind;
  if (hello.kind === "longstator") {
    $("long").hidden = false;
    if (!state.ls) state.ls = plot($("ls-chart"), "phase referred to sensor 1 [deg]", [
      { label: "sensor 1", stroke: "#1f77b4" }, { label: "sensor 2 (+3 periods)", stroke: "#ff7f0e" },
      { label: "output", stroke: "#2ca02c", width: 2 }]);
    if (hello.latest && hello.latest.long) showLong(hello.latest.long);
  } else {
    $("short").hidden = false;
    state.points = hello.points;
    const body = document.querySelector("#points tbody");
    const sel = $("chart-point");
    if (!body.children.length) {
      for (const p of hello.points) {
        const tr = document.createElement("tr");
        tr.id = `p${p}`;
        tr.innerHTML = `<td>${p}</td>` + [1, 2, 3, 4].map((j) => `<td id="p${p}-g${j}">—</td>`).join("") +
          ["joint", "width", "step", "pos", "speed"].map((k) => `<td id="p${p}-${k}">—</td>`).join("") +
          `<td class="status" id="p${p}-status">—</td>`;
        body.appendChild(tr);
        const o = document.createElement("option");
        o.value = p; o.textContent = p; sel.appendChild(o);
        state.gapData[p] = [[], [], [], [], []];
        state.speedData[p] = [[], []];
      }
      state.chartPoint = hello.points[0];
      sel.onchange = () => { state.chartPoint = Number(sel.value); redraw(); };
    }
    if (!state.gap) state.gap = plot($("gap-chart"), "gap readings [mm]",
      [1, 2, 3, 4].map((j, i) => ({ label: `probe ${j}`, stroke: ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728"][i] })));
    if (!state.speed) state.speed = plot($("speed-chart"), "speed at joints [km/h]",
      [{ label: "speed", stroke: "#9467bd", points: { show: true, size: 6 }, paths: () => null }], 160);
    const latest = (hello.latest && hello.latest.points) || {};
    for (const [p, g] of Object.entries(latest)) showGaps(p, g);
    for (const ev of hello.events || []) showEvent(ev);
  }
  showState(hello.state);
}

function showState(s) {
  if (!s) return;
  const b = $("bus");
  const label = !s.connected ? "disconnected" : s.quiet ? "quiet" : "receiving";
  b.textContent = `bus ${label}`;
  b.className = `badge ${label}`;
  const c = s.counters || {};
  const seen = state.busSeen;
  if (!seen.length || seen[seen.length - 1][0] !== label) seen.push([label, c.frames_received ?? 0]);
  $("toggle").textContent = s.connected ? "disconnect bus" : "connect bus";
  $("counters").textContent = `frames ${c.frames_received ?? 0} · lost ${c.frames_lost ?? 0} · ` +
    `reordered ${c.frames_reordered ?? 0} · late ${c.frames_late ?? 0} · filled samples ` +
    `${c.samples_filled ?? 0} · resyncs ${c.resyncs ?? 0} · sender stalls ` +
    `${c.sender_stalls ?? 0} · clock conflicts ${c.clock_conflicts ?? 0}`;
}

function showLong(l) {
  $("ls-s1").textContent = fmt(l.s1_phase, 2);
  $("ls-s2").textContent = fmt(l.s2_phase, 2);
  $("ls-phase").textContent = fmt(l.phase_deg, 2);
  $("ls-count").textContent = l.count;
  $("ls-active").textContent = l.active === 0 ? "none" : `sensor ${l.active}`;
  $("ls-alarm").textContent = l.alarm ? "ALARM" : (l.input_missing ? "input missing" : "ok");
  $("ls-alarm").className = l.alarm ? "alarm" : "";
}

function showGaps(p, g) {
  for (let j = 0; j < 4; j++) { const el = $(`p${p}-g${j + 1}`); if (el) el.textContent = fmt(g[j], 2); }
}

function showEvent(ev) {
  const p = ev.point;
  if (!$(`p${p}`)) return;
  $(`p${p}-joint`).textContent = ev.joint;
  $(`p${p}-width`).textContent = fmt(ev.width_mm, 1);
  $(`p${p}-step`).textContent = fmt(ev.step_mm, 2);
  $(`p${p}-pos`).textContent = fmt(ev.position_m, 2);
  $(`p${p}-speed`).textContent = fmt(ev.speed_mps === null ? null : ev.speed_mps * 3.6, 2);
  $(`p${p}-status`).textContent = ev.status;
  $(`p${p}-status`).title = ev.status;
  const code = ev.status_code & 15;
  $(`p${p}`).className = code === 2 ? "fault" : (code === 1 || ev.status_code > 15) ? "degraded" : "";
  const d = state.speedData[p];
  if (d && ev.speed_mps !== null) { d[0].push(ev.t); d[1].push(ev.speed_mps * 3.6); }
}

function redraw() {
  if (state.ls) state.ls.setData(state.lsData);
  if (state.gap && state.chartPoint !== null) {
    state.gap.setData(state.gapData[state.chartPoint]);
    const sd = state.speedData[state.chartPoint];
    const tt = state.gapData[state.chartPoint][0];
    if (tt.length && sd[0].length) {
      const t0 = tt[tt.length - 1] - 60;
      while (sd[0].length && sd[0][0] < t0) { sd[0].shift(); sd[1].shift(); }
    }
    state.speed.setData(sd);
  }
}

function update(m) {
  showState(m.state);
  if (m.frame_ts > 0 && (m.long || m.points)) {
    const lat = Date.now() / 1000 - m.frame_ts;
    state.lat.push(lat);
    if (state.lat.length > 2000) state.lat.shift();
    const s = [...state.lat].sort((a, b) => a - b);
    $("latency").textContent = `frame → page ${(s[Math.floor(s.length / 2)] * 1000).toFixed(0)} ms (median)`;
  }
  if (m.long) {
    const d = state.lsData;
    d[0].push(...m.t); d[1].push(...m.long.s1); d[2].push(...m.long.s2); d[3].push(...m.long.out);
    trim(d);
    showLong(m.long.latest);
  }
  if (m.points) {
    for (const [p, v] of Object.entries(m.points)) {
      showGaps(p, v.latest);
      const d = state.gapData[p];
      if (!d) continue;
      d[0].push(...m.t);
      for (let j = 0; j < 4; j++) d[j + 1].push(...v.series[j]);
      trim(d);
    }
  }
  for (const ev of m.events || []) showEvent(ev);
  redraw();
}

let ws = null;
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "hello") setup(m); else update(m);
  };
  ws.onclose = () => {
    const b = $("bus"); b.textContent = "display offline (reconnecting)"; b.className = "badge offline";
    setTimeout(connect, 1000);
  };
}
$("toggle").onclick = () => {
  if (!ws || ws.readyState !== 1) return;
  const connected = $("toggle").textContent.startsWith("disconnect");
  ws.send(JSON.stringify({ cmd: connected ? "disconnect" : "connect" }));
};
connect();
