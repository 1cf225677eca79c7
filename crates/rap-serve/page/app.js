// The page of `rap serve`: one session at a time, drawn from the API's view of it and
// kept current by its event stream. Everything the model wrote is set as text, never
// as HTML. The token (when the server has one) lives in sessionStorage only.
"use strict";

const $ = (id) => document.getElementById(id);
const CORE = ["ACTION", "OBJECT", "ROBOT POSITION", "GRIPPER_L", "GRIPPER_R"];
let current = null;      // the id of the session shown
let view = null;         // its last view
let lastEventId = 0;     // the last event seen, for reconnecting
let stream = null;       // the AbortController of the open stream
let declined = new Set(); // question ids left to the robot
let household = null;    // the server's household, when it keeps a memory

function say(text) { $("status").textContent = text; }

function token() { return sessionStorage.getItem("rap-token") || ""; }

async function api(path, options = {}) {
  const headers = Object.assign({}, options.headers || {});
  if (token()) headers["Authorization"] = "Bearer " + token();
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  const response = await fetch("/api" + path, Object.assign({}, options, { headers }));
  if (response.status === 401) { askToken(); throw new Error("This server needs its token."); }
  if (!response.ok) {
    let message = response.status + " " + response.statusText;
    try { message = (await response.json()).error || message; } catch (_) { /* not JSON */ }
    const error = new Error(message);
    error.status = response.status;
    throw error;
  }
  return response;
}

function askToken() {
  $("token-form").hidden = false;
  $("start").hidden = true;
  $("session").hidden = true;
  $("token").focus();
  say("This server needs its token.");
}

function cell(row, text, tag = "td") {
  const c = document.createElement(tag);
  c.textContent = text === null || text === undefined ? "" : String(text);
  row.appendChild(c);
  return c;
}

function drawPlan(table, plan, marks, cells) {
  table.replaceChildren();
  if (!plan) return;
  const keys = [...CORE];
  for (const step of plan) for (const k of Object.keys(step)) if (!keys.includes(k)) keys.push(k);
  const head = table.createTHead().insertRow();
  cell(head, "#", "th");
  if (marks) cell(head, "Change", "th");
  for (const k of keys) cell(head, k, "th");
  const body = table.createTBody();
  plan.forEach((step, i) => {
    const row = body.insertRow();
    const mark = marks ? marks[i] : null;
    if (mark === "added" || mark === "changed" || mark === "unsafe") row.className = mark;
    cell(row, i + 1);
    const said = { added: "+ added", changed: "~ changed", unsafe: "! unsafe" }[mark] || "";
    if (marks) cell(row, said).className = "mark";
    const changed = (cells && cells[i]) || [];
    for (const k of keys) {
      const td = cell(row, step[k] === null ? "—" : step[k]);
      // The value that changed, not only its row.
      if (mark === "changed" && changed.includes(k)) td.classList.add("changed-cell");
    }
  });
}

// Drafts of unsent answers, per session and question, in this browser's storage (shared
// by its tabs; storage may be off, and then drafts live only in the page).
function draftKey(id) { return `rap-draft:${current}:${id}`; }
function loadDraft(id) {
  try { return localStorage.getItem(draftKey(id)) || ""; } catch { return ""; }
}
function saveDraft(id, text) {
  try {
    if (text) localStorage.setItem(draftKey(id), text); else localStorage.removeItem(draftKey(id));
  } catch { /* storage off: the draft stays in the field */ }
}
function clearDrafts(ids) { for (const id of ids) saveDraft(id, ""); }

function drawQuestions(questions) {
  const list = $("questions");
  const shown = [...list.querySelectorAll("li")].map((li) => li.dataset.id).join(",");
  if (shown === questions.map((q) => q.id).join(",")) return; // keep what is being typed
  list.replaceChildren();
  declined = new Set();
  for (const q of questions) {
    const li = document.createElement("li");
    li.dataset.id = q.id;
    const label = document.createElement("label");
    label.htmlFor = "answer-" + q.id;
    label.textContent = q.text;
    if (q.chosen && q.chosen.length) {
      // The model's own choices, one per line: the person glances and may correct.
      label.textContent = "Before the plan is final, what the robot chose itself:";
      li.classList.add("chosen");
      li.appendChild(label);
      const choices = document.createElement("ol");
      choices.className = "choices";
      for (const c of q.chosen) {
        const item = document.createElement("li");
        item.textContent = c.text;
        choices.appendChild(item);
      }
      li.appendChild(choices);
    } else {
      li.appendChild(label);
    }
    const glance = !!(q.chosen && q.chosen.length);
    if (!glance && (q.importance || q.reason)) {
      const meta = document.createElement("div");
      meta.className = "meta";
      meta.textContent = [q.importance, q.reason].filter(Boolean).join(": ");
      li.appendChild(meta);
    }
    if (q.otherwise && !glance) {
      const otherwise = document.createElement("div");
      otherwise.className = "otherwise";
      otherwise.textContent = "If you leave it: " + q.otherwise;
      li.appendChild(otherwise);
    }
    const input = document.createElement("input");
    input.id = "answer-" + q.id;
    input.autocomplete = "off";
    if (q.options && q.options.length) {
      // A multiple choice: a button for each choice puts its words in the answer, so
      // that the meaning is sent, not a letter.
      label.textContent = "Which do you mean?";
      const choices = document.createElement("div");
      choices.className = "options";
      q.options.forEach((o) => {
        const b = document.createElement("button");
        b.type = "button";
        b.className = "option";
        b.textContent = o;
        b.addEventListener("click", () => {
          for (const other of choices.querySelectorAll("button")) other.setAttribute("aria-pressed", String(other === b));
          input.value = o === "something else (say what)" ? "" : o;
          input.focus();
        });
        b.setAttribute("aria-pressed", "false");
        choices.appendChild(b);
      });
      li.appendChild(choices);
      input.placeholder = "Pick one above, or say it in your own words";
    }
    if (q.chosen && q.chosen.length) input.placeholder = "What to change, by number (e.g. 2: the small pan)";
    // Enter goes on to the next question; in the last, it sends what is filled in.
    input.addEventListener("keydown", (e) => {
      if (e.key !== "Enter") return;
      e.preventDefault();
      const inputs = [...list.querySelectorAll("input")].filter((i) => !i.disabled);
      const next = inputs[inputs.indexOf(input) + 1];
      if (next) next.focus(); else $("answers-form").requestSubmit();
    });
    li.appendChild(input);
    const leave = document.createElement("button");
    leave.type = "button";
    leave.className = "leave";
    const keepWord = q.chosen && q.chosen.length ? "Keep them all" : "Leave it to the robot";
    leave.textContent = keepWord;
    leave.setAttribute("aria-pressed", "false");
    leave.addEventListener("click", () => {
      const on = !declined.has(q.id);
      if (on) declined.add(q.id); else declined.delete(q.id);
      li.classList.toggle("declined", on);
      input.disabled = on;
      leave.setAttribute("aria-pressed", String(on));
      leave.textContent = on ? keepWord + " (undo)" : keepWord;
    });
    li.appendChild(leave);
    list.appendChild(li);
    // Answers sent before (the rest still open) show as they were given; one typed and
    // not sent yet is kept in this browser, so a reload or a second tab does not lose it.
    if (q.answered && q.answer == null) leave.click();
    else if (q.answered) input.value = q.answer;
    else input.value = loadDraft(q.id);
    input.addEventListener("input", () => saveDraft(q.id, input.value));
  }
  const first = list.querySelector("input");
  if (first) first.focus();
}

function draw(v) {
  view = v;
  $("session-title").textContent = v.command;
  const over = v.state === "finished" || v.state === "failed" || v.state === "stopped";
  $("plan-box").hidden = !v.plan || over;
  drawPlan($("plan"), v.plan, v.plan_marks, v.plan_cells);
  $("plan-title").textContent = v.round > 1 ? `Current plan (round ${v.round}; marked: what the answers changed)` : "Current plan";
  $("analysis").textContent = v.analysis || "";
  $("questions-box").hidden = v.state !== "waiting";
  if (v.state === "waiting") drawQuestions(v.questions);
  $("conversation-box").hidden = v.answered.length === 0;
  const convo = $("conversation");
  convo.replaceChildren();
  for (const qa of v.answered) {
    const li = document.createElement("li");
    const q = document.createElement("div");
    q.textContent = "Robot: " + qa.question;
    const a = document.createElement("div");
    a.textContent = (qa.remembered ? "You, before (from memory): " : "You: ") + (qa.answer === null ? "(left to the robot)" : qa.answer);
    if (qa.review) {
      q.textContent = "Robot: the plan of round " + qa.round + ".";
      a.textContent = "You rejected it: " + qa.answer;
    }
    if (qa.skipped) {
      // Asked by the model, not put to the person: said, with what the robot does.
      q.textContent = "Not asked: " + qa.question;
      a.textContent = "(" + qa.skipped + (qa.otherwise ? "; otherwise: " + qa.otherwise : "") + ")";
      li.className = "skipped";
    }
    li.append(q, a);
    convo.appendChild(li);
  }
  const o = v.outcome;
  $("final-box").hidden = !over;
  const unsafe = !!(o && o.finished === "unsafe");
  $("final-box").classList.toggle("unsafe", unsafe);
  $("final-title").textContent = unsafe ? "The robot will not run this plan: it is unsafe" : "Final plan, and the first one below it";
  $("final-caption").textContent = unsafe ? "Refused plan (marked: the steps the safety rules refuse)" : "Final plan";
  if (over && o) {
    $("finish-note").textContent = o.final_plan
      ? `Finished after ${o.rounds} round(s) (${o.finished.replaceAll("_", " ")}); marked: ` +
        (v.compared_with === "rejected" ? "what changed from the plan you rejected." : "what the final plan adds to the first.")
      : unsafe
        ? "The safety rules refuse it, and the model did not make it safe when asked; nothing was run. Start a new session with another way to do it."
        : "No final plan: " + (o.failure || o.finished);
    // How the approved plan fared when it was run in its task (or why it was not run).
    const ex = o.execution;
    const note = $("execution-note");
    note.hidden = !(ex || (o.final_plan && o.failure));
    if (ex) {
      note.textContent = ex.goal_success
        ? `Ran in ${ex.world}: the goal is reached (${ex.goal.met} of ${ex.goal.total} conditions), run ${ex.attempts} time(s).`
        : `Ran in ${ex.world} (run ${ex.attempts}): ` + (ex.failed_step ? `step ${ex.failed_step} failed: ${ex.error || "refused"}.` : `every step ran, but ${ex.goal.total - ex.goal.met} goal condition(s) do not hold: ${ex.goal.unmet.join("; ")}.`);
    } else if (o.final_plan && o.failure) {
      note.textContent = o.failure;
    }
    // Never a bare "nothing missing": what the check still finds, and what was assumed.
    const open = $("still-open");
    open.replaceChildren();
    const safety = o.safety || [];
    open.hidden = !((o.final_plan || unsafe) && (o.still_open || safety.length));
    if (unsafe) {
      const head = document.createElement("p");
      head.textContent = "Why:";
      const list = document.createElement("ul");
      for (const f of safety) {
        const li = document.createElement("li");
        li.textContent = f.message;
        list.appendChild(li);
      }
      open.append(head, list);
    } else if (o.final_plan && (o.still_open || safety.length)) {
      const head = document.createElement("p");
      head.textContent = o.still_open ? "Still open: " + o.still_open + "." : "Safety notes:";
      const list = document.createElement("ul");
      for (const f of o.findings || []) {
        const li = document.createElement("li");
        li.textContent = (f.kind === "assumption" ? "assumed: " : "check: ") + f.message;
        list.appendChild(li);
      }
      for (const f of safety) {
        const li = document.createElement("li");
        li.textContent = "safety (" + f.level + "): " + f.message;
        list.appendChild(li);
      }
      open.append(head, list);
    }
    // A plan refused from the first has no first plan to show beside it.
    // Beside the final plan: the one the person rejected, when there was one, else the first.
    const below = v.compared_with === "rejected" && v.rejected_plan ? v.rejected_plan : v.initial_plan;
    $("first-figure").hidden = !below;
    $("first-caption").textContent = below === v.initial_plan ? "First plan" : "The plan you rejected";
    drawPlan($("first-plan"), below, null);
    const refusedSteps = new Set(safety.map((f) => f.step));
    const marks = unsafe ? (o.last_plan || []).map((_, i) => refusedSteps.has(i + 1) ? "unsafe" : "same") : v.final_marks;
    drawPlan($("final-plan"), o.final_plan || o.last_plan, marks, unsafe ? null : v.final_cells);
    const reviewed = o.review;
    // Nothing leaves for a robot before the person approves it.
    $("download-json").hidden = $("download-bt").hidden = !(o.final_plan && reviewed && reviewed.decision !== "rejected");
    $("review-form").hidden = !o.final_plan || !!reviewed;
    $("review-note").textContent = reviewed ? "Review: " + reviewed.decision + (reviewed.reason ? " (" + reviewed.reason + ")" : "") : "";
  }
  $("stop").hidden = over;
  if (v.state === "waiting") {
    const chosen = v.questions.some((q) => q.chosen && q.chosen.length);
    const before = v.round === 0 ? "Before the first plan" : `Round ${v.round}`;
    say(chosen ? "Before the plan is final: the robot's own choices, for you to check."
      : `${before}: ${v.questions.length} question(s) for you.`);
  }
  else if (v.state === "running") say(v.round ? `Round ${v.round + 1}: the model is planning…` : "The model is planning…");
  else if (v.state === "finished") say(o && o.review ? "Finished and reviewed." : "Finished: the final plan is ready for your review.");
  else if (v.state === "stopped") say("The session was stopped.");
  else if (unsafe) say("The plan was refused as unsafe; nothing was run.");
  else say("The session ended without a final plan.");
}

async function refresh() {
  if (!current) return;
  const v = await (await api("/sessions/" + encodeURIComponent(current))).json();
  draw(v);
}

// Reads a server-sent event stream from a fetch response (EventSource cannot send the
// token), calling `onEvent(type, id, data)` for each event.
async function readEvents(response, onEvent) {
  const reader = response.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value.replace(/\r\n?/g, "\n");
    let end;
    while ((end = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, end);
      buffer = buffer.slice(end + 2);
      let type = "message", id = null; const data = [];
      for (const line of block.split("\n")) {
        if (line.startsWith(":")) continue;
        const at = line.indexOf(":");
        const field = at < 0 ? line : line.slice(0, at);
        const val = at < 0 ? "" : line.slice(at + 1).replace(/^ /, "");
        if (field === "event") type = val;
        else if (field === "id") id = val;
        else if (field === "data") data.push(val);
      }
      if (data.length) onEvent(type, id, data.join("\n"));
    }
  }
}

let refreshing = null;
function refreshSoon() {
  if (refreshing) return;
  refreshing = setTimeout(() => { refreshing = null; refresh().catch((e) => say(e.message)); }, 30);
}

async function watch(id) {
  if (stream) stream.abort();
  current = id;
  lastEventId = 0;
  $("writing").textContent = "";
  $("start").hidden = true;
  $("session").hidden = false;
  let delay = 500;
  for (;;) {
    if (current !== id) return;
    const controller = new AbortController();
    stream = controller;
    try {
      await refresh();
      const over = view && (view.state === "failed" || view.state === "stopped" || (view.state === "finished" && view.outcome && view.outcome.review && view.outcome.review.decision !== "rejected"));
      if (over) return;
      const headers = { Accept: "text/event-stream" };
      if (lastEventId) headers["Last-Event-ID"] = String(lastEventId);
      const response = await api("/sessions/" + encodeURIComponent(id) + "/events", { headers, signal: controller.signal });
      delay = 500;
      await readEvents(response, (type, eid, data) => {
        if (eid) lastEventId = Number(eid);
        if (type === "delta") {
          $("writing-box").hidden = false;
          $("writing").textContent += JSON.parse(data).text;
          say(`The model is writing: ${$("writing").textContent.length} characters.`);
          return;
        }
        if (type === "request") $("writing").textContent = "";
        if (type === "plan" || type === "finished") $("writing-box").hidden = true;
        refreshSoon();
      });
      await refresh();
      // The stream ended: the session's task is done, or the server went away.
      if (view && (view.state === "finished" || view.state === "failed" || view.state === "stopped")) return;
    } catch (e) {
      if (controller.signal.aborted) return;
      if (e.status === 404) { noSuchSession(id); return; }
      say("Connection lost (" + e.message + "); reconnecting…");
    }
    await new Promise((r) => setTimeout(r, delay));
    delay = Math.min(delay * 2, 4000);
  }
}

// A session id the server does not know (a mistyped or old link): said, and the list
// shown instead of the session shown before.
async function noSuchSession(id) {
  if (current !== id) return;
  current = null;
  view = null;
  $("session").hidden = true;
  $("start").hidden = false;
  try { await listSessions(); } catch (_) { /* the status says what matters */ }
  say(`There is no session "${id}" on this server: pick one below or plan a new one.`);
}

async function listSessions() {
  const list = await (await api("/sessions")).json();
  const ul = $("sessions");
  ul.replaceChildren();
  for (const s of list) {
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.href = "#" + s.id;
    a.textContent = s.command;
    li.append(a, " (" + [sessionState(s), startedAt(s.id)].filter(Boolean).join(" · ") + ")");
    ul.appendChild(li);
  }
}

// A session's state as its person needs it: a finished plan is awaiting review until
// it is reviewed, then approved, edited or rejected.
function sessionState(s) {
  if (s.state === "failed" && s.outcome && s.outcome.finished === "unsafe") return "refused as unsafe";
  if (s.state !== "finished") return s.state;
  const review = s.outcome && s.outcome.review;
  return review ? review.decision : "awaiting your review";
}

// When a session began, from its id (YYYYMMDD-HHMMSS-..., the server's UTC), in the
// reader's time; nothing for an id of another form.
function startedAt(id) {
  const m = /^(\d{4})(\d{2})(\d{2})-(\d{2})(\d{2})(\d{2})-/.exec(id);
  if (!m) return "";
  const when = new Date(Date.UTC(+m[1], +m[2] - 1, +m[3], +m[4], +m[5], +m[6]));
  return "started " + when.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

// The household's facts, each with a field to correct it and a button to forget it.
async function listMemory() {
  $("memory-box").hidden = !household;
  if (!household) return;
  const path = "/households/" + encodeURIComponent(household) + "/memory";
  const { facts } = await (await api(path)).json();
  $("household").textContent = household;
  $("memory-empty").hidden = facts.length > 0;
  const table = $("memory");
  table.replaceChildren();
  if (!facts.length) return;
  const head = document.createElement("tr");
  for (const h of ["Question", "Answer", "Said", ""]) cell(head, h, "th");
  table.appendChild(head);
  for (const f of facts) {
    const tr = document.createElement("tr");
    tr.dataset.fact = f.id;
    cell(tr, f.question);
    const td = cell(tr, "");
    const input = document.createElement("input");
    input.value = f.answer;
    input.setAttribute("aria-label", "Answer to: " + f.question);
    input.className = "memory-answer";
    td.appendChild(input);
    // When it was said, in the reader's time (the server keeps milliseconds).
    cell(tr, f.said_ms ? new Date(f.said_ms).toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" }) : f.said).className = "memory-said";
    const actions = cell(tr, "");
    const save = document.createElement("button");
    save.type = "button";
    save.textContent = "Correct";
    save.className = "memory-correct";
    save.addEventListener("click", async () => {
      try {
        await api(path + "/" + f.id, { method: "PATCH", body: JSON.stringify({ answer: input.value }) });
        say("Corrected.");
        await listMemory();
      } catch (e) { say(e.message); }
    });
    const forget = document.createElement("button");
    forget.type = "button";
    forget.textContent = "Forget";
    forget.className = "memory-forget";
    forget.addEventListener("click", async () => {
      // Forgetting cannot be undone: asked first.
      if (!confirm(`Forget what this household said: “${f.question} ${f.answer}”?`)) return;
      try {
        await api(path + "/" + f.id, { method: "DELETE" });
        say("Forgotten.");
        await listMemory();
      } catch (e) { say(e.message); }
    });
    actions.append(save, " ", forget);
    table.appendChild(tr);
  }
}

async function route() {
  const id = decodeURIComponent(location.hash.slice(1));
  if (id) { watch(id); return; }
  if (stream) stream.abort();
  current = null;
  $("session").hidden = true;
  $("start").hidden = false;
  await listSessions();
  await listMemory();
  say("Ready.");
  $("command").focus();
}

async function start() {
  try {
    const info = await (await api("/info")).json();
    $("token-form").hidden = true;
    $("profile").textContent = info.robot || info.profile;
    $("model").textContent = info.model;
    household = info.memory ? info.household : null;
    // A server with a simulator offers its tasks: with a task, the command may be empty.
    $("task").hidden = $("task-label").hidden = !info.virtualhome;
    if (!$("max-questions").dataset.set) {
      $("max-questions").value = info.max_questions ?? "";
      $("max-questions").dataset.set = "1";
    }
    $("command").required = !info.virtualhome;
    for (const e of document.querySelectorAll(".profile-name")) e.textContent = info.robot || info.profile;
    await route();
  } catch (e) {
    if ($("token-form").hidden) {
      say("The server cannot be reached (" + e.message + "); trying again…");
      setTimeout(start, 2000);
    }
  }
}

async function download(format) {
  const response = await api(`/sessions/${encodeURIComponent(current)}/export/${format}`);
  const url = URL.createObjectURL(await response.blob());
  const a = document.createElement("a");
  a.href = url;
  a.download = format === "bt" ? "plan.xml" : "plan.json";
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

async function review(body) {
  try {
    const v = await (await api(`/sessions/${encodeURIComponent(current)}/review`, { method: "POST", body: JSON.stringify(body) })).json();
    if (body.decision === "reject") $("reject-reason").value = "";
    draw(v);
    if (body.decision === "reject") watch(current);
  } catch (e) { say(e.message); }
}

document.addEventListener("DOMContentLoaded", () => {
  $("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    sessionStorage.setItem("rap-token", $("token").value.trim());
    $("token").value = "";
    start();
  });
  $("command-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    const command = $("command").value.trim();
    const task = $("task").value.trim();
    // A command of spaces: said, not silently ignored. A long one goes to the server,
    // which says how long a command may be (the field does not cut it).
    if (!command && !task) {
      say("Type what the robot should do first, e.g. “Make scrambled egg.”");
      $("command").focus();
      return;
    }
    $("plan-button").disabled = true;
    try {
      const body = task ? { command, virtualhome: task } : { command };
      // The budget field: a number is this session's limit; empty is no limit.
      const most = $("max-questions").value.trim();
      body.max_questions = most === "" ? null : Number(most);
      const { id } = await (await api("/sessions", { method: "POST", body: JSON.stringify(body) })).json();
      $("command").value = "";
      $("task").value = "";
      location.hash = id;
    } catch (err) { say(err.message); }
    $("plan-button").disabled = false;
  });
  // A draft typed in another tab of this browser shows here too, unless this field has
  // its own words.
  window.addEventListener("storage", (e) => {
    const prefix = `rap-draft:${current}:`;
    if (!e.key || !e.key.startsWith(prefix)) return;
    const input = $("answer-" + e.key.slice(prefix.length));
    if (input && !input.disabled && (!input.value || input.value === e.oldValue)) input.value = e.newValue || "";
  });
  $("answers-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    // Only what is filled in, and what was left to the robot on purpose: a blank field
    // is a question still to answer, never "leave it to the robot".
    const answers = [];
    let open = 0;
    for (const q of view.questions) {
      const text = $("answer-" + q.id).value.trim();
      if (declined.has(q.id)) answers.push({ question_id: q.id, answer: null });
      else if (text) answers.push({ question_id: q.id, answer: text });
      else if (!q.answered) open += 1;
    }
    if (!answers.length) {
      say("Type an answer, or press “Leave it to the robot”, for each question.");
      return;
    }
    $("send-answers").disabled = true;
    try {
      const sent = await (await api(`/sessions/${encodeURIComponent(current)}/answers`, { method: "POST", body: JSON.stringify({ answers }) })).json();
      clearDrafts(answers.map((a) => a.question_id));
      draw(sent);
      if (open) say(`Kept ${answers.length} answer(s); ${open} question(s) still wait for yours (or “Leave it to the robot”).`);
    } catch (err) { say(err.message); }
    $("send-answers").disabled = false;
  });
  $("approve").addEventListener("click", () => review({ decision: "approve" }));
  $("reject").addEventListener("click", () => {
    const reason = $("reject-reason").value.trim();
    if (!reason) { say("Say why you reject the plan."); $("reject-reason").focus(); return; }
    review({ decision: "reject", reason });
  });
  $("download-json").addEventListener("click", () => download("json").catch((e) => say(e.message)));
  $("download-bt").addEventListener("click", () => download("bt").catch((e) => say(e.message)));
  $("stop").addEventListener("click", async () => {
    if (!confirm("Stop this session? It ends without a plan; answers you typed stay here.")) return;
    try { draw(await (await api(`/sessions/${encodeURIComponent(current)}`, { method: "DELETE" })).json()); } catch (e) { say(e.message); }
  });
  $("back").addEventListener("click", (e) => { e.preventDefault(); location.hash = ""; route(); });
  window.addEventListener("hashchange", route);
  start();
});
