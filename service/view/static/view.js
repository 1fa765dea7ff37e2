// The live view: one card per device, updated from the server's WebSocket (10 times a second).
"use strict";

const HISTORY_S = 6;           // sensor time shown in the angle plot
const TIMELINE_S = 30;         // wall time shown in the status strip
const SILENT_AFTER_S = 0.3;    // the daemon's input_timeout_s: a sensor not heard this long is silent
const STATUS_COLOURS = { ok: "#2e8b57", degraded: "#d98c00", calibrating: "#3f6fb5", estimating: "#3f6fb5",
                         no_input: "#c0392b" };
const cards = {};
const cockpit = { updates: 0, rate: 0, cards };  // read by the browser test
window.cockpit = cockpit;

function element(tag, attributes, parent) {
  const node = document.createElement(tag);
  Object.assign(node, attributes);
  if (parent) parent.appendChild(node);
  return node;
}

function newCard(name) {
  const root = element("section", { className: "device" }, document.getElementById("devices"));
  root.dataset.device = name;
  const title = element("h2", {}, root);
  element("span", { textContent: name }, title);
  const state = element("span", { className: "state", textContent: "-" }, title);
  const calibration = element("span", { className: "calibration" }, title);
  const plotBox = element("div", {}, root);
  const timeline = element("canvas", { className: "timeline", width: 540, height: 10 }, root);
  const columns = element("div", { className: "columns" }, root);
  const sensors = element("table", { className: "sensors" }, columns);
  const counters = element("div", { className: "counters" }, columns);
  const plot = new uPlot({
    width: 540, height: 190, legend: { live: false },
    scales: { x: { time: false } },
    axes: [{ label: "sensor time (s)" }, { label: "knee flexion (deg)" }],
    series: [{}, { label: "estimate", stroke: "#1f5fa8", width: 2 },
             { label: "+2σ", stroke: "#9bbbe0" }, { label: "-2σ", stroke: "#9bbbe0" },
             { label: "truth", stroke: "#222", dash: [4, 3] }],
    bands: [{ series: [2, 3], fill: "rgba(31,95,168,0.15)" }],
  }, [[], [], [], [], []], plotBox);
  const card = { name, root, state, calibration, plot, timeline, sensors, counters, estimates: [], truth: new Map(),
                 states: [], renders: 0, lastT: null, sensorRows: {} };
  cards[name] = card;
  return card;
}

function addData(card, update) {
  for (const [t, angle, variance, status] of update.estimates) {
    if (status > 1) continue;  // calibrating, no_input: the angle means nothing
    card.estimates.push([t, angle, Math.sqrt(variance)]);
    card.lastT = t;
  }
  for (const [t, angle] of update.truth) card.truth.set(Math.round(t * 50), angle);
  const newest = card.estimates.length ? card.estimates[card.estimates.length - 1][0] : 0;
  while (card.estimates.length && card.estimates[0][0] < newest - HISTORY_S) card.estimates.shift();
  for (const key of card.truth.keys()) if (key / 50 < newest - HISTORY_S) card.truth.delete(key);
}

function drawPlot(card) {
  const t = [], mean = [], upper = [], lower = [], truth = [];
  for (const [time, angle, sigma] of card.estimates) {
    t.push(time); mean.push(angle); upper.push(angle + 2 * sigma); lower.push(angle - 2 * sigma);
    const known = card.truth.get(Math.round(time * 50));
    truth.push(known === undefined ? null : known);
  }
  card.plot.setData([t, mean, upper, lower, truth]);
  card.renders += 1;
}

function drawTimeline(card, wallS) {
  const ctx = card.timeline.getContext("2d");
  const width = card.timeline.width;
  card.states = card.states.filter(([time]) => time > wallS - TIMELINE_S);
  ctx.clearRect(0, 0, width, card.timeline.height);
  card.states.forEach(([time, state], k) => {
    const next = k + 1 < card.states.length ? card.states[k + 1][0] : wallS;
    const x0 = (time - wallS + TIMELINE_S) / TIMELINE_S * width, x1 = (next - wallS + TIMELINE_S) / TIMELINE_S * width;
    ctx.fillStyle = STATUS_COLOURS[state] || "#888";
    ctx.fillRect(x0, 0, Math.max(1, x1 - x0), card.timeline.height);
  });
}

function drawSensors(card, sensors) {
  for (const [name, input] of Object.entries(sensors)) {
    let row = card.sensorRows[name];
    if (!row) {
      const tr = element("tr", {}, card.sensors);
      const dot = element("span", { className: "dot" }, element("td", {}, tr));
      dot.dataset.sensor = name;
      element("td", { textContent: name }, tr);
      row = card.sensorRows[name] = { dot, rate: element("td", {}, tr), age: element("td", {}, tr) };
    }
    const live = input.age_s !== null && input.age_s < SILENT_AFTER_S;
    row.dot.dataset.live = String(live);
    row.rate.textContent = input.rate_hz === null || input.rate_hz === undefined ? "-" : `${input.rate_hz.toFixed(0)} Hz`;
    row.age.textContent = input.age_s === null ? "never" : `${(input.age_s * 1000).toFixed(0)} ms ago`;
  }
}

function drawCounters(card, update) {
  const c = update.counters || {};
  const rejected = Object.entries(c).filter(([k]) => k.startsWith("rejected_")).reduce((sum, [, v]) => sum + v, 0);
  const rows = [["accepted", c.accepted || 0], ["published", c.published || 0], ["rejected", rejected],
                ["dropped", c.dropped_overload || 0], ["frames skipped", update.frames_skipped || 0],
                ["queued", update.queued || 0], ["calibrations", (c.calibrations_requested || 0) + " asked, " +
                 (c.rejected_calibration_refused || 0) + " refused, " + (c.calibrations_resumed || 0) + " resumed"]];
  card.counters.replaceChildren(...rows.map(([k, v]) => element("div", { textContent: `${k}: ${v}` })));
}

function apply(update) {
  for (const [name, device] of Object.entries(update.devices)) {
    const card = cards[name] || newCard(name);
    addData(card, device);
    drawPlot(card);
    if (device.state) {
      card.state.dataset.state = device.state;
      card.state.textContent = device.state;
      const last = card.states[card.states.length - 1];
      if (!last || last[1] !== device.state) card.states.push([update.wall_s, device.state]);
    }
    drawTimeline(card, update.wall_s);
    drawSensors(card, device.sensors);
    drawCounters(card, device);
    const event = device.calibration;
    const calibrated = device.state && !["calibrating", "no_input"].includes(device.state);
    card.calibration.textContent = (calibrated ? "calibrated" : "not calibrated") +
      (event ? ` (last: ${event.event} at t=${event.t.toFixed(1)} s)` : "");
  }
  cockpit.updates += 1;
}

function connect() {
  const socket = new WebSocket(`ws://${location.host}/updates`);
  const status = document.getElementById("connection");
  socket.onopen = () => { status.textContent = "live"; status.dataset.connected = "true"; };
  socket.onmessage = (message) => apply(JSON.parse(message.data));
  socket.onclose = () => {
    status.textContent = "reconnecting"; status.dataset.connected = "false";
    setTimeout(connect, 1000);
  };
}

let counted = 0;
setInterval(() => {  // updates drawn in the last second
  cockpit.rate = cockpit.updates - counted;
  counted = cockpit.updates;
  document.getElementById("update-rate").textContent = cockpit.rate;
}, 1000);
connect();
