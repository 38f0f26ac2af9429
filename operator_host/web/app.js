// The pilot's page: streams both WebXR controllers to operator-host over a WebSocket at the
// headset's frame rate, and shows the link and the vehicle state the operator sends back.
// Message format: operator_host/controller.py. Pose frame: local-floor (y up, forward -z).
"use strict";

const page = {
  socket: null,
  status: null,
  sent: 0,
  session: null,
};

function show(id, text, cls) {
  const cell = document.getElementById(id);
  cell.textContent = text;
  if (cls !== undefined) cell.className = cls;
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const socket = new WebSocket(`${scheme}://${location.host}/ws`);
  socket.onopen = () => {
    show("link", "connected", "ok");
    socket.send(JSON.stringify({ type: "hello", agent: navigator.userAgent }));
  };
  socket.onclose = () => {
    show("link", "disconnected: retrying", "bad");
    page.socket = null;
    setTimeout(connect, 1000);
  };
  socket.onmessage = (event) => {
    const status = JSON.parse(event.data);
    if (status.type === "status") render(status);
  };
  page.socket = socket;
}

function render(status) {
  page.status = status;
  show("vehicle", status.vehicle_online ? "online" : "offline", status.vehicle_online ? "ok" : "bad");
  show("mode", status.mode || "–");
  show("failsafe", status.failsafe || "–", status.failsafe && status.failsafe !== "none" ? "bad" : "ok");
  const p = status.position_enu_m;
  show("position", p ? p.map((v) => v.toFixed(2)).join(", ") : "–");
  show("streaming", status.streaming ? "streaming" : (status.setpoints_blocked || "not streaming"),
       status.streaming ? "ok" : "warn");
  show("clutch", status.clutched ? "engaged" : "released");
  show("gripper", status.gripper_closed ? "closed" : "open");
  show("rejected", String(status.input ? status.input.rejected : 0));
}

function hand(source, frame, space) {
  const pose = frame.getPose(source.gripSpace || source.targetRaySpace, space);
  const gamepad = source.gamepad;
  // No pose: not tracked. (pose.emulatedPosition is not used: emulators set it on every pose;
  // a controller that keeps reporting one frozen pose is caught by operator-host instead.)
  const p = pose ? pose.transform.position : null;
  const q = pose ? pose.transform.orientation : null;
  const clamp = (v) => Math.max(-1, Math.min(1, v || 0));
  const value = (i) => (gamepad.buttons[i] ? Math.max(0, Math.min(1, gamepad.buttons[i].value)) : 0);
  return {
    position_m: p ? [p.x, p.y, p.z] : null,
    orientation_xyzw: q ? [q.x, q.y, q.z, q.w] : null,
    trigger: value(0),
    grip: value(1),
    buttons: gamepad.buttons.slice(0, 16).map((b) => b.pressed),
    thumbstick: [clamp(gamepad.axes[2]), -clamp(gamepad.axes[3])], // forward is +y here
  };
}

function onFrame(time, frame) {
  const session = frame.session;
  session.requestAnimationFrame(onFrame);
  const message = { type: "controllers", left: null, right: null };
  for (const source of session.inputSources) {
    if (source.gamepad && (source.handedness === "left" || source.handedness === "right")) {
      message[source.handedness] = hand(source, frame, page.space);
    }
  }
  if (page.socket && page.socket.readyState === WebSocket.OPEN) {
    page.lastMessage = message;
    page.socket.send(JSON.stringify(message));
    page.sent += 1;
    if (page.sent % 30 === 0) show("sent", String(page.sent));
  }
  // In the headset the whole view is the link state: green streaming, amber online, red down.
  const gl = page.gl;
  const status = page.status;
  const colour = !page.socket ? [0.5, 0, 0] : status && status.streaming ? [0, 0.35, 0]
    : status && status.vehicle_online ? [0.45, 0.3, 0] : [0.5, 0, 0];
  gl.bindFramebuffer(gl.FRAMEBUFFER, session.renderState.baseLayer.framebuffer);
  gl.clearColor(colour[0], colour[1], colour[2], 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
}

async function enterVR() {
  const session = await navigator.xr.requestSession("immersive-vr", { optionalFeatures: ["local-floor"] });
  const gl = document.getElementById("canvas").getContext("webgl", { xrCompatible: true });
  page.gl = gl;
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) }); // no frames without it
  try {
    page.space = await session.requestReferenceSpace("local-floor");
  } catch (error) {
    page.space = await session.requestReferenceSpace("local");
  }
  session.addEventListener("end", () => { page.session = null; show("xr-note", "VR session ended"); });
  page.session = session;
  show("xr-note", "in VR: streaming controllers");
  session.requestAnimationFrame(onFrame);
}

async function setUp() {
  connect();
  const button = document.getElementById("enter");
  if (!navigator.xr) {
    show("xr-note", window.isSecureContext ? "this browser has no WebXR" : "WebXR needs https or localhost");
    return;
  }
  if (!(await navigator.xr.isSessionSupported("immersive-vr"))) {
    show("xr-note", "no VR headset available to this browser");
    return;
  }
  button.disabled = false;
  button.onclick = () => enterVR().catch((error) => show("xr-note", `cannot enter VR: ${error}`));
}

setUp();
