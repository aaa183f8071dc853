// The experimenter's dashboard: create participants, start/resume/stop them, watch every
// running session, download logs, run the analysis. The token lives in an HttpOnly cookie.
"use strict";

const $ = (id) => document.getElementById(id);

for (const c of window.CONDITIONS) {
  $("condition").append(Object.assign(document.createElement("option"), { value: c, textContent: c }));
}

async function api(path, body) {
  const res = await fetch(path, {
    method: body === undefined ? "GET" : "POST",
    headers: { "Content-Type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const doc = await res.json();
  if (!res.ok) throw new Error(doc.error || res.statusText);
  return doc;
}

$("create").onsubmit = async (ev) => {
  ev.preventDefault();
  const out = $("create-result");
  try {
    const doc = await api("/api/participants", { participant: $("pid").value, condition: $("condition").value, speech: $("speech").checked });
    out.className = "";
    out.textContent = `created ${doc.participant} (${doc.condition}, ${doc.assignment})`;
    $("pid").value = "";
  } catch (e) {
    out.className = "error";
    out.textContent = e.message;
  }
};

function cell(text) { return Object.assign(document.createElement("td"), { textContent: text ?? "" }); }

function render(rows) {
  const body = document.querySelector("#sessions tbody");
  body.replaceChildren();
  for (const r of rows) {
    const tr = document.createElement("tr");
    tr.dataset.participant = r.participant;
    tr.dataset.state = r.state;
    tr.append(cell(r.participant), cell(r.condition), cell(r.state + (r.error ? `: ${r.error}` : "")),
      cell(r.phase), cell(r.session ? `${r.session} / ${r.round}` : ""), cell(r.step),
      cell(r.team_reward == null ? "" : Math.round(r.team_reward)),
      cell(r.time_left == null ? (r.waiting_for ? `waiting: ${r.waiting_for}` : "") : `${r.time_left.toFixed(1)} s`),
      cell(r.connected ? "open" : "closed"));
    const link = document.createElement("td");
    const url = new URL(r.link, location.href).href;
    link.append(Object.assign(document.createElement("a"), { href: url, textContent: "participant page", target: "_blank", className: "plink" }));
    const log = document.createElement("td");
    if (r.log) log.append(Object.assign(document.createElement("a"), { href: `/api/participants/${r.participant}/log`, textContent: `${r.log} (${r.log_bytes} B)` }));
    const act = document.createElement("td");
    const running = r.state === "running";
    const start = Object.assign(document.createElement("button"), { textContent: r.log ? "resume" : "start", className: "start" });
    start.disabled = running || r.state === "complete";
    start.onclick = () => api(`/api/participants/${r.participant}/start`, {}).catch((e) => alert(e.message));
    const stop = Object.assign(document.createElement("button"), { textContent: "stop", className: "stop" });
    stop.disabled = !running;
    stop.onclick = () => api(`/api/participants/${r.participant}/stop`, {}).catch((e) => alert(e.message));
    act.append(start, " ", stop);
    tr.append(link, log, act);
    body.append(tr);
  }
}

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}/ws/dashboard`);
  ws.onopen = () => { $("connection").textContent = "live"; $("connection").classList.remove("down"); };
  ws.onclose = () => { $("connection").textContent = "reconnecting…"; $("connection").classList.add("down"); setTimeout(connect, 1500); };
  ws.onmessage = (ev) => { const msg = JSON.parse(ev.data); if (msg.type === "status") render(msg.participants); };
}

$("analyze").onclick = async () => {
  $("analysis-text").textContent = "analysing…";
  try {
    const doc = await api("/api/analyze", {});
    $("analysis-text").textContent = doc.text;
    if (doc.plot) { $("analysis-plot").src = `${doc.plot}?t=${Date.now()}`; $("analysis-plot").hidden = false; }
  } catch (e) {
    $("analysis-text").textContent = e.message;
  }
};
connect();
