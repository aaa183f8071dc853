// The participant's page: renders the station's snapshots and sends answers that name the
// prompt they answer. The page holds no state of the task: the server's snapshot is the truth.
"use strict";

const LEVELS = ["out", "low", "medium", "high", "burned down"];
const $ = (id) => document.getElementById(id);
const secret = location.pathname.split("/").pop();
let ws = null;
let snap = null; // the last snapshot
let prompt = null; // the open prompt, with its local deadline
let pick = { human: null, robot: null };
let spokenFor = null;
let rendered = null; // the question and pick the buttons were last built for
let live = false; // whether the station's state arrived on the open connection

function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${proto}://${location.host}/ws/p/${secret}`);
  ws.onclose = () => { setConnection(false); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "snapshot") { setConnection(true); render(msg); }
    else if (msg.error) $("feedback").textContent = msg.error;
  };
}

// Controls work only while the page shows the station's live state: from the first snapshot
// of a connection until it drops (then every control is disabled, until the state is back).
function setConnection(up) {
  if (up === live) return;
  const el = $("connection");
  el.textContent = up ? "connected" : "connection lost: reconnecting…";
  el.classList.toggle("down", !up);
  document.body.dataset.connection = up ? "up" : "down";
  $("live-area").disabled = !up;
  live = up;
}

function send(value) {
  if (!live || !prompt || !ws || ws.readyState !== WebSocket.OPEN) return;
  ws.send(JSON.stringify({ type: "answer", prompt: prompt.id, value }));
  $("feedback").textContent = "";
}

function show(id) {
  for (const s of ["intro", "round", "questionnaire", "message"]) $(s).hidden = s !== id;
}

function render(msg) {
  const samePrompt = prompt && msg.prompt && msg.prompt.id === prompt.id;
  snap = msg;
  const screen = msg.screen;
  if (msg.prompt) {
    const deadline = msg.prompt.remaining == null ? null : performance.now() + msg.prompt.remaining * 1000;
    prompt = { ...msg.prompt, deadline };
  } else {
    prompt = null;
  }
  if (!samePrompt) pick = { human: null, robot: null };
  document.body.dataset.prompt = prompt ? prompt.id : "";
  document.body.dataset.kind = prompt ? prompt.kind : "";
  document.body.dataset.phase = screen.phase;
  const rnd = screen.round;
  $("where").textContent = rnd
    ? `${rnd.session}, round ${rnd.round} — ${rnd.label} — step ${(screen.step || 0) + (screen.phase === "round" ? 1 : 0)} — team reward ${fmt(screen.team_reward)}`
    : "";
  if (msg.stopped || screen.phase === "stopped") return message(`The session was stopped: ${msg.stopped || screen.message}`);
  if (screen.phase === "error") return message(`The session stopped on an error; please call the experimenter. (${screen.message})`);
  if (screen.phase === "done") return message("The study is complete. Thank you!");
  if (prompt && prompt.kind === "continue") {
    show("intro");
    $("intro-text").textContent = prompt.text;
    return;
  }
  if (prompt && prompt.kind === "likert") return renderLikert(prompt, samePrompt);
  if (screen.phase === "robot-learning") {
    const l = screen.learning || {};
    return message(`The robot is practising (${l.label || ""}): ${Math.round(l.seconds || 0)} s`);
  }
  if (screen.phase === "waiting" || !screen.fires) return message("Waiting for the session to start…");
  show("round");
  if (screen.live) watchTable();
  renderFires(prompt && prompt.fires ? prompt.fires : screen.fires);
  renderTurn(screen);
  renderSpeech(screen);
  renderLast(screen);
}

let liveSocket = null;
window.liveFrames = 0;
function watchTable() {
  if (liveSocket) return;
  const proto = location.protocol === "https:" ? "wss" : "ws";
  liveSocket = new WebSocket(`${proto}://${location.host}/ws/live/${secret}`);
  liveSocket.binaryType = "blob";
  const img = $("live");
  img.hidden = false;
  liveSocket.onmessage = (ev) => {
    const old = img.src;
    img.src = URL.createObjectURL(ev.data);
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    window.liveFrames += 1;
  };
  liveSocket.onclose = () => { liveSocket = null; };
}

function message(text) {
  show("message");
  $("message-text").textContent = text;
}

function fmt(x) { return x == null ? "—" : (Math.round(x * 10) / 10).toString(); }

function renderFires(levels) {
  const box = $("fires");
  box.replaceChildren();
  levels.forEach((v, i) => {
    const d = document.createElement("div");
    d.className = `fire l${v}`;
    d.dataset.fire = "ABCDE"[i];
    d.dataset.level = v;
    // Intensity as a meter of three segments (as the table's three lights per cup).
    const meter = [1, 2, 3].map((k) => `<span class="seg${v !== 4 && k <= v ? " on" : ""}"></span>`).join("");
    d.innerHTML = `<div class="name">${"ABCDE"[i]}</div><div class="meter">${meter}</div>` +
      `<div class="level">${v === 4 ? "burned down" : `intensity ${v} (${LEVELS[v]})`}</div>`;
    box.appendChild(d);
  });
}

function choiceButtons(row, actions, onPick, selected) {
  const span = document.querySelector(`.choices[data-row="${row}"]`);
  span.replaceChildren();
  actions.forEach((name, i) => {
    const b = document.createElement("button");
    b.textContent = name === "WAIT" ? "Wait" : name;
    b.dataset.action = i;
    if (selected === i) b.classList.add("selected");
    b.onclick = () => onPick(i);
    span.appendChild(b);
  });
}

function renderTurn(screen) {
  for (const k of ["initiate", "respond", "choose"]) $(`controls-${k}`).hidden = !(prompt && prompt.kind === k);
  const bubble = $("robot-message");
  const text = prompt && prompt.robot_message;
  bubble.hidden = !text;
  bubble.textContent = text ? `Robot: ${text}` : "";
  if (text && spokenFor !== prompt.id) { spokenFor = prompt.id; speak(text); }
  $("opener").textContent = !prompt
    ? (screen.board && screen.phase === "round" ? "Now press the button of your fire on the table (no press for Wait)." : "")
    : prompt.kind === "initiate"
    ? "You open this step: suggest actions for both of you, or tell the robot your own action."
    : "The robot opened this step.";
  $("countdown").hidden = !(prompt && prompt.deadline != null);
  if (!prompt) { rendered = null; return; }
  // Rebuild the buttons only when the question or the pick changed (a refresh keeps them).
  const key = `${prompt.id}:${pick.human}:${pick.robot}`;
  if (key === rendered) return;
  rendered = key;
  const actions = prompt.actions;
  if (prompt.kind === "initiate") {
    choiceButtons("human", actions, (i) => { pick.human = i; renderTurn(screen); }, pick.human);
    choiceButtons("robot", actions, (i) => { pick.robot = i; renderTurn(screen); }, pick.robot);
    $("do-suggest").disabled = pick.human == null || pick.robot == null;
    $("do-update").disabled = pick.human == null;
  } else if (prompt.kind === "respond") {
    choiceButtons("reject", actions, (i) => send({ type: "reject", human: i }));
  } else if (prompt.kind === "choose") {
    choiceButtons("choose", actions, (i) => send({ type: "choose", human: i }));
  }
}

// Speech: the microphone streams 16 kHz PCM; what the server heard is shown, never used unasked.
let micSocket = null;
function renderSpeech(screen) {
  $("speech").hidden = !screen.speech;
  const heard = prompt && prompt.heard;
  $("heard").hidden = !heard;
  if (!heard) return;
  $("heard-text").textContent = heard.answer
    ? `I heard: “${heard.text}”.`
    : `I heard “${heard.text || "…"}”, which is no answer here: please say it again, or click.`;
  $("use-heard").hidden = !heard.answer;
}

async function startMic() {
  if (micSocket) return;
  const stream = await navigator.mediaDevices.getUserMedia({ audio: { channelCount: 1 } });
  const ctx = new AudioContext({ sampleRate: 16000 });
  const proto = location.protocol === "https:" ? "wss" : "ws";
  micSocket = new WebSocket(`${proto}://${location.host}/ws/mic/${secret}`);
  micSocket.binaryType = "arraybuffer";
  const src = ctx.createMediaStreamSource(stream);
  const proc = ctx.createScriptProcessor(4096, 1, 1);
  proc.onaudioprocess = (e) => {
    if (!micSocket || micSocket.readyState !== WebSocket.OPEN) return;
    const f = e.inputBuffer.getChannelData(0);
    const pcm = new Int16Array(f.length);
    for (let i = 0; i < f.length; i++) pcm[i] = Math.max(-32768, Math.min(32767, Math.round(f[i] * 32767)));
    micSocket.send(pcm.buffer);
  };
  src.connect(proc);
  proc.connect(ctx.destination);
  micSocket.onclose = () => { micSocket = null; $("mic-state").textContent = "microphone off"; };
  $("mic-state").textContent = `listening (${ctx.sampleRate} Hz)`;
}

function renderLast(screen) {
  const l = screen.last;
  if (!l) { $("last").textContent = ""; return; }
  const said = l.messages.map((m) => `${m.from === "robot" ? "Robot" : "You"}: ${m.text}`).join(" · ");
  $("last").textContent = `Last step — ${said} → you: ${l.you}, robot: ${l.robot}` +
    `${l.timed_out ? " (time was up: the robot decided)" : ""}; reward ${fmt(l.reward)}`;
}

function renderLikert(p, same) {
  show("questionnaire");
  $("likert-title").textContent = p.title || "Please rate each statement";
  const form = $("likert");
  if (!same || !form.children.length) {
    form.replaceChildren();
    for (const s of p.statements) {
      const div = document.createElement("div");
      div.className = "statement";
      div.dataset.key = s.key;
      div.append(Object.assign(document.createElement("p"), { textContent: s.text }));
      for (let v = 1; v <= 5; v++) {
        const label = document.createElement("label");
        const input = Object.assign(document.createElement("input"), { type: "radio", name: s.key, value: v });
        input.onchange = likertReady;
        label.append(input, ` ${v}`);
        div.append(label);
      }
      form.append(div);
    }
  }
  likertReady();
}

function likertAnswers() {
  const out = {};
  for (const s of prompt.statements) {
    const c = document.querySelector(`input[name="${s.key}"]:checked`);
    if (!c) return null;
    out[s.key] = Number(c.value);
  }
  return out;
}

function likertReady() { $("do-likert").disabled = !(prompt && prompt.kind === "likert" && likertAnswers()); }

function speak(text) {
  if ("speechSynthesis" in window) {
    try { speechSynthesis.cancel(); speechSynthesis.speak(new SpeechSynthesisUtterance(text)); } catch (e) { /* no voice */ }
  }
}

function tick() {
  if (live && prompt && prompt.deadline != null) { // offline, the station's countdown waits too
    const left = Math.max(0, (prompt.deadline - performance.now()) / 1000);
    $("countdown-text").textContent = `${left.toFixed(1)} s`;
    $("countdown-bar").style.width = `${prompt.time_limit ? (100 * left) / prompt.time_limit : 0}%`;
  }
  requestAnimationFrame(tick);
}

function keyAction(key) {
  const k = key.toUpperCase();
  if ("ABCDE".includes(k) && k.length === 1) return "ABCDE".indexOf(k);
  if (k === "W") return 5;
  return null;
}

document.addEventListener("keydown", (ev) => {
  if (!live || !prompt) return;
  if (prompt.kind === "continue" && ev.key === "Enter") return send({ type: "continue" });
  if (ev.key === "Enter" && prompt.heard && prompt.heard.answer && !(prompt.kind === "initiate" && pick.human != null)) {
    return send(prompt.heard.answer);
  }
  const a = keyAction(ev.key);
  if (prompt.kind === "initiate") {
    if (a != null) { if (ev.shiftKey) pick.robot = a; else pick.human = a; renderTurn(snap.screen); }
    else if (ev.key === "Enter" && pick.human != null && pick.robot != null) send({ type: "suggest", human: pick.human, robot: pick.robot });
    else if ((ev.key === "u" || ev.key === "U") && pick.human != null) send({ type: "update", human: pick.human });
  } else if (prompt.kind === "respond") {
    if (ev.key === "y" || ev.key === "Y") send({ type: "accept" });
    else if (a != null) send({ type: "reject", human: a });
  } else if (prompt.kind === "choose" && a != null) {
    send({ type: "choose", human: a });
  }
});

$("begin").onclick = () => send({ type: "continue" });
$("mic").onclick = () => startMic().catch((e) => { $("mic-state").textContent = `no microphone: ${e.message}`; });
$("use-heard").onclick = () => { if (prompt && prompt.heard && prompt.heard.answer) send(prompt.heard.answer); };
$("do-suggest").onclick = () => send({ type: "suggest", human: pick.human, robot: pick.robot });
$("do-update").onclick = () => send({ type: "update", human: pick.human });
$("do-accept").onclick = () => send({ type: "accept" });
$("do-likert").onclick = () => { const a = likertAnswers(); if (a) send({ answers: a }); };
connect();
tick();
