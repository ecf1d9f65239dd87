// The landing page's form: build the 21 inputs from GET /model, POST /fk, show the joints.
// Plain JavaScript, no libraries, relative URLs (the service may be mounted under a prefix).
"use strict";

const base = new URL(".", document.baseURI);
const api = (path) => new URL(path, base).toString();

// the page's own buttons; the model's presets (GET /model) are added beside them
const PRESETS = {
  rest: {},
  bad: { pip_I: 200 },
};

// bones drawn between joints: wrist to each MCP, then along each finger
const FINGER_JOINTS = {
  T: ["mcp", "dip", "tip"],
  I: ["mcp", "pip", "dip", "tip"],
  M: ["mcp", "pip", "dip", "tip"],
  R: ["mcp", "pip", "dip", "tip"],
  L: ["mcp", "pip", "dip", "tip"],
};
const COLOURS = { T: "#e8785a", I: "#f0b450", M: "#78be6e", R: "#5aa0dc", L: "#aa78d2" };

let parameters = [];

function el(tag, attrs = {}, text) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (text !== undefined) node.textContent = text;
  return node;
}

function buildForm(model) {
  parameters = model.parameters;
  const box = document.getElementById("parameters");
  box.textContent = "";
  const groups = new Map();
  for (const p of parameters) {
    if (!groups.has(p.group)) groups.set(p.group, []);
    groups.get(p.group).push(p);
  }
  for (const [group, items] of groups) {
    const fieldset = el("fieldset");
    fieldset.append(el("legend", {}, group));
    for (const p of items) {
      const label = el("label", { title: p.meaning });
      const range = p.min === null ? "any" : `${p.min} .. ${p.max}`;
      label.append(el("span", { class: "name" }, p.name));
      // min/max only as hints: an out-of-range value goes to the service, which explains it
      const input = el("input", {
        type: "number", step: "any", name: p.name, id: `p-${p.name}`, value: "0",
        "aria-label": `${p.name} (${p.unit}, ${range})`,
      });
      label.append(input, el("span", { class: "range" }, `${p.unit} ${range}`));
      fieldset.append(label);
    }
    box.append(fieldset);
  }
  const limit = model.limits && model.limits.max_batch;
  if (limit) document.getElementById("max-batch").textContent = `at most ${limit} poses`;
  buildPresets(model.presets || []);
}

function buildPresets(presets) {
  const bad = document.querySelector("[data-preset=bad]");
  for (const preset of presets) {
    PRESETS[preset.name] = preset.theta;
    const button = el("button", { type: "button", "data-preset": preset.name,
      title: `the preset, also a pose by its name: {"theta": "${preset.name}"}` }, preset.name);
    button.addEventListener("click", () => setPreset(preset.name));
    bad.before(button, " ");
  }
}

function currentRequest() {
  const theta = {};
  for (const p of parameters) {
    const raw = document.getElementById(`p-${p.name}`).value.trim();
    if (raw === "") continue;
    const value = Number(raw);
    theta[p.name] = Number.isFinite(value) ? value : raw; // let the service name a bad value
  }
  for (const k of Object.keys(theta)) if (theta[k] === 0) delete theta[k];
  return { theta, clamp: document.getElementById("clamp").checked };
}

function showCurl(body) {
  const json = JSON.stringify(body);
  document.getElementById("curl").textContent =
    `curl -s -X POST ${api("fk")} \\\n  -H 'Content-Type: application/json' \\\n  -d '${json}'`;
}

function setPreset(name) {
  const values = PRESETS[name] || {};
  for (const p of parameters) {
    document.getElementById(`p-${p.name}`).value = values[p.name] ?? 0;
  }
  document.getElementById("clamp").checked = false;
  showCurl(currentRequest());
}

function drawView(svg, joints, axisH, axisV) {
  svg.textContent = "";
  const pts = Object.values(joints);
  const hs = pts.map((p) => p[axisH]);
  const vs = pts.map((p) => p[axisV]);
  const span = Math.max(Math.max(...hs) - Math.min(...hs), Math.max(...vs) - Math.min(...vs), 1);
  const scale = 260 / span;
  const ch = (Math.max(...hs) + Math.min(...hs)) / 2;
  const cv = (Math.max(...vs) + Math.min(...vs)) / 2;
  const X = (p) => 150 + (p[axisH] - ch) * scale;
  const Y = (p) => 150 - (p[axisV] - cv) * scale; // SVG y grows downwards
  const ns = "http://www.w3.org/2000/svg";
  const line = (a, b, colour) => {
    const l = document.createElementNS(ns, "line");
    l.setAttribute("x1", X(a)); l.setAttribute("y1", Y(a));
    l.setAttribute("x2", X(b)); l.setAttribute("y2", Y(b));
    l.setAttribute("stroke", colour); l.setAttribute("stroke-width", "5");
    l.setAttribute("stroke-linecap", "round");
    svg.append(l);
  };
  for (const [f, names] of Object.entries(FINGER_JOINTS)) {
    line(joints.wrist, joints[`${f}_mcp`], "#c9a98f");
    for (let i = 0; i + 1 < names.length; i++) {
      line(joints[`${f}_${names[i]}`], joints[`${f}_${names[i + 1]}`], COLOURS[f]);
    }
  }
  for (const [name, p] of Object.entries(joints)) {
    const c = document.createElementNS(ns, "circle");
    c.setAttribute("cx", X(p)); c.setAttribute("cy", Y(p)); c.setAttribute("r", "3.5");
    c.setAttribute("fill", "#333");
    const title = document.createElementNS(ns, "title");
    title.textContent = `${name}: ${p.map((v) => v.toFixed(1)).join(", ")}`;
    c.append(title);
    svg.append(c);
  }
}

function showResult(answer) {
  const tbody = document.querySelector("#joints tbody");
  tbody.textContent = "";
  for (const [name, p] of Object.entries(answer.joints)) {
    const row = el("tr", { "data-joint": name });
    row.append(el("td", {}, name));
    for (const v of p) row.append(el("td", {}, v.toFixed(2)));
    tbody.append(row);
  }
  drawView(document.getElementById("view-front"), answer.joints, 0, 1);
  drawView(document.getElementById("view-side"), answer.joints, 2, 1);
  document.getElementById("raw").textContent = JSON.stringify(answer, null, 2);
  document.getElementById("result").hidden = false;
}

async function submit(event) {
  event.preventDefault();
  const status = document.getElementById("status");
  const error = document.getElementById("error");
  const body = currentRequest();
  showCurl(body);
  error.hidden = true;
  status.textContent = "computing\u2026";
  try {
    const t0 = performance.now();
    const response = await fetch(api("fk"), {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(body),
    });
    const answer = await response.json();
    const ms = (performance.now() - t0).toFixed(1);
    if (!response.ok) {
      document.getElementById("result").hidden = true; // no stale joints beside an error
      status.textContent = `HTTP ${response.status}: the service refused the pose`;
      error.textContent = `${answer.detail}\n\n${JSON.stringify(answer, null, 2)}`;
      error.hidden = false;
      return;
    }
    const clamped = answer.clamped.length ? `; clamped: ${answer.clamped.join(", ")}` : "";
    status.textContent = `HTTP ${response.status} in ${ms} ms${clamped}`;
    showResult(answer);
  } catch (err) {
    status.textContent = `request failed: ${err}`;
  }
}

async function main() {
  for (const span of document.querySelectorAll(".base-url")) span.textContent = api("");
  document.getElementById("fk-form").addEventListener("submit", submit);
  for (const b of document.querySelectorAll("[data-preset]")) {
    b.addEventListener("click", () => setPreset(b.dataset.preset));
  }
  try {
    const response = await fetch(api("model"));
    buildForm(await response.json());
    setPreset(PRESETS.pointing ? "pointing" : "rest");
  } catch (err) {
    document.getElementById("parameters").textContent = `could not load /model: ${err}`;
  }
}

main();
