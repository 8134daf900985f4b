// Bi-Hap operator station page: the paper's game screen (Fig. 5b) over a WebSocket.
// Plain JS, no build step, nothing loaded from elsewhere. The station (bihap_eval.station)
// sends {type:"config"} once and {type:"state"} at its display rate; this page draws them
// and, while it holds control and the page is the input source, sends {type:"input", yaw}.
(() => {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const game = $("game"), gctx = game.getContext("2d");
  const hand = $("hand"), hctx = hand.getContext("2d");
  const watchOnly = new URLSearchParams(location.search).has("watch");
  let ws = null, config = null, state = null, control = { you: false, controller: null, source: "page" };
  let ef = 0, efSent = NaN, seq = 0, lastSend = 0, backoff = 500;
  const keys = { left: false, right: false, fine: false };
  let drag = null, gamepadName = "none", lastRumble = 0;
  const SEND_PERIOD_MS = 20;          // at most 50 inputs/s (the station's limit is higher)
  const KEY_RATE = 0.6, FINE_RATE = 0.15, PAD_RATE = 1.0;   // rad/s
  const DRAG_GAIN = 0.004, WHEEL_STEP = 0.02;              // rad/px, rad/notch
  const fmt = (x, n = 3) => (x === null || x === undefined || !isFinite(x)) ? "-" : Number(x).toFixed(n);

  // ------------------------------------------------------------------ link
  function connect() {
    ws = new WebSocket(`ws://${location.host}/ws`);
    ws.onopen = () => { backoff = 500; setLink(true); };
    ws.onclose = () => { setLink(false); setTimeout(connect, backoff); backoff = Math.min(backoff * 2, 5000); };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === "config") onConfig(msg);
      else if (msg.type === "state") onState(msg);
      else if (msg.type === "control") { control = msg; renderControl(); }
      else if (msg.type === "rejected") $("rejected-detail").textContent = `last: ${msg.reason} (${msg.detail})`;
    };
  }
  function send(obj) { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj)); }
  function setLink(up) { const el = $("link"); el.textContent = up ? "connected" : "disconnected"; el.className = "pill " + (up ? "ok" : "bad"); }

  function onConfig(msg) {
    const first = config === null;
    config = msg;
    if (first && !watchOnly) send({ type: "claim" });
  }

  let formFilled = false;
  function fillForm(st) {   // the session's settings into the form, once (then the experimenter edits)
    if (formFilled || !st || !st.subject) return;
    formFilled = true;
    $("subject").value = st.subject; $("condition").value = st.condition; $("scene-select").value = st.scene;
    $("trials").value = st.trials; $("trial-duration").value = st.trial_duration;
  }

  function onState(msg) {
    fillForm(msg.study);
    state = msg;
    if (msg.control) control = msg.control;
    if (msg.page_yaw !== null && !control.you) ef = msg.page_yaw;   // watchers follow the controller
    render();
  }

  // ------------------------------------------------------------------ input
  function canInput() { return control.you && control.source !== "device"; }
  function clamp(x) { const L = config ? config.yaw_limit : Math.PI / 2; return Math.max(-L, Math.min(L, x)); }
  function nudge(d) { if (canInput()) ef = clamp(ef + d); }

  document.addEventListener("keydown", (e) => {
    if (e.target && (e.target.tagName === "INPUT" || e.target.tagName === "SELECT")) return;
    if (e.key === "ArrowLeft") keys.left = true;
    else if (e.key === "ArrowRight") keys.right = true;
    else if (e.key === "Home") { if (canInput()) ef = 0; }
    else return;
    keys.fine = e.shiftKey;
    e.preventDefault();
  });
  document.addEventListener("keyup", (e) => {
    if (e.key === "ArrowLeft") keys.left = false;
    else if (e.key === "ArrowRight") keys.right = false;
    keys.fine = e.shiftKey;
  });
  window.addEventListener("blur", () => { keys.left = keys.right = false; });
  for (const c of [game, hand]) {
    c.addEventListener("pointerdown", (e) => { drag = e.clientX; c.setPointerCapture(e.pointerId); });
    c.addEventListener("pointermove", (e) => { if (drag !== null) { nudge((e.clientX - drag) * DRAG_GAIN); drag = e.clientX; } });
    c.addEventListener("pointerup", () => { drag = null; });
    c.addEventListener("wheel", (e) => { nudge(-Math.sign(e.deltaY) * WHEEL_STEP); e.preventDefault(); }, { passive: false });
  }

  let tPrev = performance.now();
  function inputLoop() {
    const now = performance.now(), dt = Math.min((now - tPrev) / 1000, 0.1);
    tPrev = now;
    const rate = keys.fine ? FINE_RATE : KEY_RATE;
    if (keys.left !== keys.right) nudge((keys.right ? 1 : -1) * rate * dt);
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    const pad = Array.from(pads || []).find((p) => p && p.connected);
    gamepadName = pad ? pad.id.slice(0, 30) : "none";
    if (pad && pad.axes.length) {
      const a = pad.axes[0];
      if (Math.abs(a) > 0.15) nudge(Math.sign(a) * (Math.abs(a) - 0.15) / 0.85 * PAD_RATE * dt);
      rumble(pad, now);
    }
    if (canInput() && ef !== efSent && now - lastSend >= SEND_PERIOD_MS) {
      send({ type: "input", yaw: Number(ef.toFixed(6)), seq: ++seq });
      efSent = ef; lastSend = now;
    }
    $("page-yaw").textContent = fmt(ef);
    $("gamepad").textContent = gamepadName;
  }
  setInterval(inputLoop, 10);

  function rumble(pad, now) {   // the vibration cue, approximately, when feedback is on
    const on = state && state.study && state.study.condition === "on";
    const amp = state && state.command ? state.command.vibration_amplitude : 0;
    if (!on || !amp || !pad.vibrationActuator || now - lastRumble < 100) return;
    lastRumble = now;
    pad.vibrationActuator.playEffect("dual-rumble", { duration: 120, strongMagnitude: amp, weakMagnitude: amp }).catch(() => {});
  }

  // ------------------------------------------------------------------ drawing
  function drawGame() {
    const W = game.width, H = game.height, cx = W / 2, cy = H / 2, R = Math.min(W, H) / 2 - 10;
    gctx.clearRect(0, 0, W, H);
    const g = (state && state.game) || (config ? config.game : { white_radius: 0.25, blue_radius: 0.4 });
    const disc = (r, color) => { gctx.beginPath(); gctx.arc(cx, cy, r, 0, 2 * Math.PI); gctx.fillStyle = color; gctx.fill(); };
    disc(R, "#2fa45a"); disc(R * g.blue_radius, "#3d7bf0"); disc(R * g.white_radius, "#ffffff");
    gctx.fillStyle = "rgba(0,0,0,0.55)"; gctx.font = "13px system-ui"; gctx.textAlign = "center";
    gctx.fillText("Far From Target", cx, cy - R * 0.72);
    gctx.fillStyle = "#ffffff"; gctx.fillText("Near Target", cx, cy - R * (g.white_radius + g.blue_radius) / 2 - 4);
    const dot = state && state.dot;
    if (dot && dot.x !== null) {
      const x = cx + dot.x * R;
      gctx.beginPath(); gctx.arc(x, cy, 11, 0, 2 * Math.PI); gctx.fillStyle = "#e8322b"; gctx.fill();
      gctx.lineWidth = 2; gctx.strokeStyle = "#000"; gctx.stroke();
      game.dataset.dotX = dot.x.toFixed(4);
    }
    game.dataset.region = dot && dot.region ? dot.region : "";
  }

  function square(ctx, cx, cy, side, yaw, style, dashed) {
    ctx.save(); ctx.translate(cx, cy); ctx.rotate(-yaw);   // canvas turns clockwise: -yaw is CCW
    ctx.setLineDash(dashed ? [6, 5] : []); ctx.lineWidth = dashed ? 2 : 3; ctx.strokeStyle = style;
    ctx.strokeRect(-side / 2, -side / 2, side, side);
    ctx.beginPath(); ctx.moveTo(0, 0); ctx.lineTo(side / 2, 0); ctx.stroke();   // the cube's +x face
    ctx.restore();
  }

  function drawHand() {
    const W = hand.width, H = hand.height, cx = W / 2, cy = H / 2 + 10;
    hctx.clearRect(0, 0, W, H);
    hctx.fillStyle = "#d9b38c"; hctx.beginPath(); hctx.roundRect(cx - 95, cy - 80, 190, 170, 40); hctx.fill();
    hctx.fillStyle = "#c79f77";
    for (let i = 0; i < 4; i++) { hctx.beginPath(); hctx.roundRect(cx - 90 + i * 47, cy - 150, 36, 80, 16); hctx.fill(); }
    hctx.beginPath(); hctx.roundRect(cx + 90, cy - 40, 30, 90, 14); hctx.fill();
    if (!state) return;
    if (state.goal !== null) square(hctx, cx, cy, 100, state.goal, "#ffffff", true);
    if (state.object_yaw !== null) {
      hctx.save(); hctx.translate(cx, cy); hctx.rotate(-state.object_yaw);
      hctx.fillStyle = "rgba(232,50,43,0.85)"; hctx.fillRect(-45, -45, 90, 90); hctx.restore();
      square(hctx, cx, cy, 90, state.object_yaw, "#7a140f", false);
    }
    const t = state.target_yaw !== null ? state.target_yaw : state.page_yaw;
    if (t !== null) {
      hctx.save(); hctx.translate(cx, cy); hctx.rotate(-t); hctx.strokeStyle = "#f0b429"; hctx.lineWidth = 3;
      hctx.beginPath(); hctx.moveTo(0, 0); hctx.lineTo(80, 0); hctx.lineTo(70, -6); hctx.moveTo(80, 0); hctx.lineTo(70, 6);
      hctx.stroke(); hctx.restore();
    }
    hctx.fillStyle = "#9aa4b1"; hctx.font = "12px system-ui"; hctx.textAlign = "left";
    hctx.fillText("red: cube · dashed: target · yellow: EF_t", 8, H - 8);
  }

  function bar(id, frac, signed) {
    const el = $(id), f = Math.max(-1, Math.min(1, frac || 0));
    if (signed) { el.style.left = (f < 0 ? 50 + 50 * f : 50) + "%"; el.style.width = Math.abs(50 * f) + "%"; }
    else { el.style.left = "0"; el.style.width = Math.abs(100 * f) + "%"; }
  }

  function renderControl() {
    const el = $("control");
    if (control.you) { el.textContent = "you control"; el.className = "pill ok"; }
    else if (control.controller) { el.textContent = "watching (another page controls)"; el.className = "pill watch"; }
    else { el.textContent = "nobody controls"; el.className = "pill"; }
    $("source").textContent = control.source_text || "";
    for (const id of ["apply", "start", "next", "stop", "release"]) $(id).disabled = !control.you;
    if (state && state.study && !state.study.game_ready) { $("start").disabled = true; $("start").title = "waiting for the game node"; }
    $("claim").disabled = control.you;
  }

  function render() {
    drawGame(); drawHand(); renderControl();
    const s = state, sc = s.score, st = s.study || {};
    $("score").textContent = sc ? sc.fit_count : "0"; $("score").dataset.fit = sc ? sc.fit_count : 0;
    $("targets").textContent = sc ? sc.targets_completed : "0";
    $("region").textContent = s.dot ? s.dot.label : "-"; $("region").dataset.region = s.dot && s.dot.region ? s.dot.region : "";
    if (sc && config) {
      const dur = st.trial_duration || config.game.trial_duration;
      $("timer").textContent = sc.finished ? `finished (${dur.toFixed(0)} s)` :
        sc.elapsed < 0 ? `warm-up ${(-sc.elapsed).toFixed(1)} s` : `${sc.elapsed.toFixed(1)} / ${dur.toFixed(0)} s`;
    }
    $("scene").textContent = sc ? sc.scene : (st.scene || "-");
    $("feedback").textContent = st.condition || "-";
    $("object-yaw").textContent = fmt(s.object_yaw) + " rad"; $("goal-yaw").textContent = fmt(s.goal) + " rad";
    $("target-yaw").textContent = fmt(s.target_yaw) + " rad"; $("error").textContent = s.dot ? fmt(s.dot.error, 4) + " rad" : "-";
    const off = st.condition === "off";
    $("feedback-cues").hidden = off; $("feedback-off").hidden = !off;
    const fb = s.feedback, cmd = s.command, range = config ? config.torque_range : 0.03;
    $("fb-state").textContent = fb ? fb.state : "-";
    const tau = cmd ? cmd.torque : (fb ? fb.torque : null);
    $("torque").textContent = tau === null ? "-" : (tau * 1000).toFixed(2) + " mN·m"; bar("torque-bar", tau / range, true);
    const vib = cmd ? cmd.vibration_amplitude : (fb ? fb.vibration_amplitude : 0);
    $("vib").textContent = vib ? `${fmt(vib, 2)} @ ${cmd ? fmt(cmd.vibration_frequency, 0) : "-"} Hz` : "0"; bar("vib-bar", vib, false);
    $("load").textContent = fb ? fmt(fb.workload, 2) : "-"; bar("load-bar", fb ? fb.workload : 0, false);
    $("phase").textContent = st.phase || "-"; $("trial").textContent = st.trial ? `${st.trial} / ${st.trials}` : "-";
    $("study-message").textContent = st.message || "";
    const cd = $("countdown");
    if (st.phase === "countdown" && st.countdown !== null) { cd.hidden = false; cd.textContent = Math.ceil(st.countdown) || "go"; }
    else if (sc && st.phase === "running" && sc.elapsed < 0) { cd.hidden = false; cd.textContent = "ready"; }
    else cd.hidden = true;
    $("done-trials").innerHTML = "";
    for (const d of st.done || []) {
      const li = document.createElement("li"); li.textContent = `trial ${d.trial}: ${d.outcome}, ${d.fit_count === null ? "-" : d.fit_count} points`;
      $("done-trials").appendChild(li);
    }
    const c = s.counters || {};
    $("rejected").textContent = c.rejected_total || 0;
  }

  // ------------------------------------------------------------------ study controls
  $("apply").onclick = () => send({ type: "study", action: "configure", subject: $("subject").value,
    condition: $("condition").value, scene: $("scene-select").value, trials: parseInt($("trials").value, 10),
    trial_duration: parseFloat($("trial-duration").value) });
  $("start").onclick = () => send({ type: "study", action: "start" });
  $("next").onclick = () => send({ type: "study", action: "next" });
  $("stop").onclick = () => send({ type: "study", action: "stop" });
  $("claim").onclick = () => send({ type: "claim" });
  $("release").onclick = () => send({ type: "release" });

  // for tests and the curious: what the page shows, as numbers
  window.bihap = {
    view: () => ({ connected: !!(ws && ws.readyState === WebSocket.OPEN), config, state, control, ef, seq,
      dotX: state && state.dot ? state.dot.x : null, region: state && state.dot ? state.dot.region : null,
      score: state && state.score ? state.score.fit_count : null }),
  };
  connect();
})();
