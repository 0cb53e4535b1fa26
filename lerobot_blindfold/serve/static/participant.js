// The participant's page: consent, then one game step per key press over a websocket (protocol.py).
// The keys are the pygame window's (ui/game_input.py): arrows; heist adds diagonals (two arrows within
// 50 ms, or Q/E/Z/C); Backspace redoes the level from its first frame, Enter skips it.
"use strict";

const token = location.pathname.split("/").pop();
const $ = (id) => document.getElementById(id);
const canvas = $("view");
const ctx = canvas.getContext("2d");
const ARROWS = { ArrowLeft: "left", ArrowRight: "right", ArrowUp: "up", ArrowDown: "down" };
const DIAGONALS = { q: "up_left", e: "up_right", z: "down_left", c: "down_right" };
const CHORD_MS = 50;
const QUEUE_MAX = 3; // keys pressed while a step is in flight wait here (one step per press, in order)

let ws = null;
let hello = null;
let phase = "connecting"; // consent | ready | playing | ending | finished
let seq = null; // the frame the next key acts on
let keyAt = null; // when the key of the step in flight was pressed
let lastLatency = null; // key-to-frame time of the previous step, sent with the next message
let busy = false;
let queue = [];
const held = new Set();
let chord = new Set();
let chordTimer = null;
let game = null; // the game of the frame on screen decides what the arrows mean (maze: 4 moves, heist: 8)

function show(section) {
  for (const id of ["consent", "game", "finished"]) $(id).hidden = id !== section;
}

function say(text) {
  $("message").textContent = text || "";
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  ws = new WebSocket(`${scheme}//${location.host}/ws/${token}`);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => (typeof ev.data === "string" ? onMessage(JSON.parse(ev.data)) : onFrame(ev.data));
  ws.onclose = (ev) => {
    busy = false;
    if (ev.code === 4001) return say("This study is open in another tab; continue there.");
    if (ev.code === 4403) return say("This link is not valid.");
    say("Connection lost; reconnecting…");
    setTimeout(connect, 1000);
  };
}

function send(obj) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj));
}

function setProgress(p) {
  $("progress").max = p.total;
  $("progress").value = p.done;
}

function keysHelp(game) {
  const moves = game === "heist" ? "arrows, two arrows together or Q/E/Z/C: move" : "arrows: move";
  return `${moves} · Backspace: redo the level · Enter: skip it`;
}

function showCard(next, text) {
  phase = "ready";
  $("card").hidden = false;
  const where = `${next.game} · ${next.condition} · level ${next.block_done + 1} of ${next.block_total}`;
  $("card-text").textContent = text ? `${text} Next: ${where}.` : `Next: ${where}.`;
  $("card-hint").textContent = next.instructions;
  $("keys").textContent = keysHelp(next.game);
  $("next-button").focus();
}

function onMessage(m) {
  if (m.type === "hello") {
    hello = m;
    $("pid").textContent = m.pid;
    setProgress(m.progress);
    phase = m.state;
    busy = false;
    queue = [];
    if (m.state === "consent") return show("consent");
    if (m.state === "finished") return show("finished");
    show("game");
    say("");
    if (m.state === "ready") showCard(m.next, "");
    // playing / ending: the current frame follows
  } else if (m.type === "episode_end") {
    say(""); // the "Saving…" of the last frame: it is saved now
    setProgress(m.progress);
    const what = m.skipped ? "Level skipped." : m.success ? "Level solved!" : "Out of steps.";
    if (m.next === null) {
      phase = "finished";
      return show("finished");
    }
    showCard(m.next, what);
  } else if (m.type === "error") {
    busy = false; // the step was refused: the next key may go
    say(`server: ${m.error}`);
    pump();
  }
}

async function onFrame(buf) {
  const n = new DataView(buf).getUint32(0);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const bitmap = await createImageBitmap(new Blob([new Uint8Array(buf, 4 + n)], { type: header.mime }));
  ctx.drawImage(bitmap, 0, 0, canvas.width, canvas.height);
  const latency = keyAt === null ? null : Math.round((performance.now() - keyAt) * 100) / 100;
  keyAt = null;
  busy = false;
  seq = header.seq;
  game = header.game;
  $("card").hidden = true;
  show("game");
  setProgress(header.progress);
  $("keys").textContent = keysHelp(header.game);
  $("status").textContent =
    `${header.game} · ${header.condition} · level ${header.block_done + 1} of ${header.block_total}` +
    ` · step ${header.step} / ${header.limit}`;
  canvas.dataset.seq = header.seq;
  canvas.dataset.step = header.step;
  if (header.done) {
    phase = "ending";
    queue = [];
    say("Saving…");
    send({ type: "ack", seq: header.seq, lat: latency });
  } else {
    phase = "playing";
    say("");
    lastLatency = latency;
    pump();
  }
}

function pump() {
  if (busy || phase !== "playing" || seq === null || queue.length === 0) return;
  const cmd = queue.shift();
  busy = true;
  keyAt = cmd.at;
  send({ ...cmd.msg, seq, lat: lastLatency });
  lastLatency = null;
}

function push(msg, at) {
  if (msg.type !== "move") queue = []; // redo / skip drop the moves still waiting
  if (queue.length >= QUEUE_MAX) return;
  queue.push({ msg, at });
  pump();
}

function move(name, at) {
  push({ type: "move", move: name }, at);
}

function flushChord() {
  const keys = new Set([...chord, ...held]);
  chord = new Set();
  clearTimeout(chordTimer);
  chordTimer = null;
  const dx = keys.has("right") - keys.has("left");
  const dy = keys.has("up") - keys.has("down");
  if (dx === 0 && dy === 0) return;
  const v = dy > 0 ? "up" : dy < 0 ? "down" : "";
  const h = dx > 0 ? "right" : dx < 0 ? "left" : "";
  move(v && h ? `${v}_${h}` : v || h, performance.now());
}

document.addEventListener("keydown", (e) => {
  const arrow = ARROWS[e.key];
  const diagonal = DIAGONALS[e.key.toLowerCase()];
  if (phase === "ready" && (e.key === " " || e.key === "Enter")) {
    e.preventDefault();
    if (!e.repeat) $("next-button").click();
    return;
  }
  const gameKey = arrow || diagonal || ["Backspace", "Enter", " "].includes(e.key);
  if (gameKey && !$("game").hidden) e.preventDefault(); // no page scrolling or navigation under the game
  if (phase !== "playing" || e.repeat) return; // holding a key is one press, as in the pygame window
  const at = performance.now();
  if (e.key === "Backspace") return push({ type: "redo" }, at);
  if (e.key === "Enter") return push({ type: "skip" }, at);
  if (arrow) {
    held.add(arrow);
    if (game !== "heist") return move(arrow, at);
    chord.add(arrow);
    if (chordTimer === null) chordTimer = setTimeout(flushChord, CHORD_MS);
  } else if (diagonal && game === "heist") {
    if (chordTimer !== null) flushChord();
    move(diagonal, at);
  }
});

document.addEventListener("keyup", (e) => {
  const arrow = ARROWS[e.key];
  if (arrow) held.delete(arrow);
});

$("agree").addEventListener("change", () => {
  $("consent-button").disabled = !$("agree").checked;
});
$("consent-button").addEventListener("click", () => send({ type: "consent", version: hello.consent_version }));
$("next-button").addEventListener("click", () => {
  if (phase !== "ready") return;
  $("card").hidden = true;
  phase = "starting";
  send({ type: "next" });
});

connect();
