// The pilot's page: the link to operator-host, the controllers streamed to it, the status shown.
// The 3D avatar (avatar.js) draws the robot in its world; without its libraries the page falls
// back to a status view (in the headset: one colour, green streaming, amber online, red down).
//
// Page → operator (JSON text; operator_host/ingest.py validates it): {"type": "controllers",
// "left", "right", "received"} every headset frame, {"type": "ack", "received"} every flat frame and
// between frames every ACK_EVERY_MS while frames come in. `received` counts the frames taken in, so
// operator-host keeps only a few in flight: a page whose main thread stalls gets no queue of old state.
// Operator → page: binary msgpack {n, sent_ns, frames: {key: message}} (operator_host/webxr.py),
// or JSON text {"type": "status", ...} when operator-host has no avatar libraries.
// Controller poses: the target-ray space (where the controller points: forward −z), local-floor.

const STALE_MS = 400; // no operator or vehicle status for this long: the banner says STALE
const BANNER_CHECK_MS = 50; // the banner is checked this often besides every frame (slow renderers)
const CLOCK_WINDOW = 256; // batches over which the page ↔ operator clock offset is estimated
const ACK_EVERY_MS = 20; // between frames, acknowledge what came at least this often

export const page = {
  socket: null,
  decode: null, // @msgpack/msgpack's decode, once loaded
  avatar: null,
  status: null, // operator/status: the operator's feedback (mode, clutch, setpoint, ...)
  vehicleStatus: null,
  received: 0, // frames received from operator-host (acknowledged in every message sent)
  lastAckMs: -Infinity,
  sent: 0,
  lastStatusMs: -Infinity,
  lastVehicleStatusMs: -Infinity,
  offsets: [], // page clock − operator clock + transport, ms, per batch (the minimum is the offset)
  offsetMs: 0,
  banner: "",
  bannerSinceMs: 0,
  session: null,
};
window.page = page;

export function wallMs() {
  return performance.timeOrigin + performance.now();
}

function show(id, text, cls) {
  const cell = document.getElementById(id);
  cell.textContent = text;
  if (cls !== undefined) cell.className = cls;
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const socket = new WebSocket(`${scheme}://${location.host}/ws`);
  socket.binaryType = "arraybuffer";
  socket.onopen = () => {
    show("link", "connected", "ok");
    socket.send(JSON.stringify({ type: "hello", agent: navigator.userAgent }));
  };
  socket.onclose = () => {
    show("link", "disconnected: retrying", "bad");
    page.socket = null;
    setTimeout(connect, 1000);
  };
  socket.onmessage = (event) => receive(event.data);
  page.socket = socket;
}

function receive(data) {
  const arrivedMs = wallMs();
  page.received += 1;
  if (typeof data === "string") { // operator-host without the avatar's libraries
    const status = JSON.parse(data);
    if (status.type === "status") onOperatorStatus(status, arrivedMs);
    return;
  }
  const batch = page.decode(new Uint8Array(data));
  page.offsets.push(arrivedMs - batch.sent_ns / 1e6);
  if (page.offsets.length > CLOCK_WINDOW) page.offsets.shift();
  page.offsetMs = Math.min(...page.offsets);
  for (const [key, message] of Object.entries(batch.frames)) {
    if (key === "operator/status") onOperatorStatus(message, arrivedMs);
    else if (key === "vehicle/status") { page.vehicleStatus = message; page.lastVehicleStatusMs = arrivedMs; }
    if (page.avatar) page.avatar.receive(key, message, arrivedMs);
  }
  if (arrivedMs - page.lastAckMs > ACK_EVERY_MS) acknowledge(arrivedMs);
}

function acknowledge(nowMs) {
  if (send({ type: "ack", received: page.received })) page.lastAckMs = nowMs;
}

function onOperatorStatus(status, arrivedMs) {
  page.status = status;
  page.lastStatusMs = arrivedMs;
  show("vehicle", status.vehicle_online ? "online" : "offline", status.vehicle_online ? "ok" : "bad");
  show("mode", status.mode || "–");
  show("failsafe", status.failsafe || "–", status.failsafe && status.failsafe !== "none" ? "bad" : "ok");
  const p = status.position_enu_m;
  show("position", p ? p.map((v) => v.toFixed(2)).join(", ") : "–");
  show("streaming", status.streaming ? "streaming" : (status.setpoints_blocked || "not streaming"),
       status.streaming ? "ok" : "warn");
  show("clutch", clutchText(status), status.clutched ? "ok" : undefined);
  show("gripper", status.gripper_closed ? "closed" : "open");
  const vehicleRejected = page.vehicleStatus
    ? Object.values(page.vehicleStatus.rejected).reduce((a, b) => a + b, 0) : 0;
  show("rejected", `${vehicleRejected} / ${status.input ? status.input.rejected : 0}`);
}

export function clutchText(status) {
  if (!status) return "–";
  if (status.clutched) return "engaged";
  return status.clutch_note || "released";
}

// What the banner says now: LINK LOST (no WebSocket, or no vehicle), STALE (no operator or vehicle
// status for STALE_MS: the operator or the vehicle is frozen), or "" when all is live.
export function bannerText(nowMs) {
  if (!page.socket || page.socket.readyState !== WebSocket.OPEN) return "LINK LOST";
  if (nowMs - page.lastStatusMs > STALE_MS) return "STALE";
  if (!page.status || !page.status.vehicle_online) return "LINK LOST";
  if (page.decode && nowMs - page.lastVehicleStatusMs > STALE_MS) return "STALE";
  return "";
}

function hand(source, frame, space) {
  const pose = frame.getPose(source.targetRaySpace, space);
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

function send(message) {
  if (page.socket && page.socket.readyState === WebSocket.OPEN) {
    page.socket.send(JSON.stringify(message));
    return true;
  }
  return false;
}

// Once per drawn frame (headset or flat): stream the controllers (or acknowledge), show staleness.
export function tick(frame, space) {
  const nowMs = wallMs();
  if (frame && space) {
    const message = { type: "controllers", left: null, right: null, received: page.received };
    for (const source of frame.session.inputSources) {
      if (source.gamepad && (source.handedness === "left" || source.handedness === "right")) {
        message[source.handedness] = hand(source, frame, space);
      }
    }
    if (send(message)) {
      page.sent += 1;
      page.lastAckMs = nowMs;
      if (page.sent % 30 === 0) show("sent", String(page.sent));
    }
  } else {
    acknowledge(nowMs);
  }
  updateBanner(nowMs);
  return nowMs;
}

function updateBanner(nowMs) {
  const banner = bannerText(nowMs);
  if (banner === page.banner) return;
  page.banner = banner;
  page.bannerSinceMs = nowMs;
  const element = document.getElementById("banner");
  element.textContent = banner;
  element.style.display = banner ? "block" : "none";
}

// The headset without the avatar's libraries: the whole view is the link state.
function fallbackFrame(time, frame) {
  const session = frame.session;
  session.requestAnimationFrame(fallbackFrame);
  tick(frame, page.space);
  const gl = page.gl;
  const status = page.status;
  const colour = page.banner === "LINK LOST" ? [0.5, 0, 0] : status && status.streaming ? [0, 0.35, 0]
    : [0.45, 0.3, 0];
  gl.bindFramebuffer(gl.FRAMEBUFFER, session.renderState.baseLayer.framebuffer);
  gl.clearColor(colour[0], colour[1], colour[2], 1);
  gl.clear(gl.COLOR_BUFFER_BIT);
}

async function fallbackEnterVR(session) {
  const gl = document.createElement("canvas").getContext("webgl", { xrCompatible: true });
  page.gl = gl;
  session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) }); // no frames without it
  try {
    page.space = await session.requestReferenceSpace("local-floor");
  } catch (error) {
    page.space = await session.requestReferenceSpace("local");
  }
  session.requestAnimationFrame(fallbackFrame);
}

async function enterVR() {
  const session = await navigator.xr.requestSession("immersive-vr", { optionalFeatures: ["local-floor"] });
  session.addEventListener("end", () => { page.session = null; show("xr-note", "VR session ended"); });
  if (page.avatar) await page.avatar.enterVR(session);
  else await fallbackEnterVR(session);
  page.session = session;
  show("xr-note", "in VR: streaming controllers");
}

async function loadAvatar() {
  try {
    const [{ decode }, { createAvatar }] = await Promise.all([import("@msgpack/msgpack"), import("./avatar.js")]);
    page.decode = decode;
    page.avatar = createAvatar(document.getElementById("view"), page);
    const button = document.getElementById("next-view");
    const next = () => { button.textContent = `View: ${page.avatar.nextView()}`; };
    button.onclick = next;
    window.addEventListener("keydown", (event) => { if (event.key === "v" || event.key === "V") next(); });
  } catch (error) {
    page.avatarError = String(error);
    document.getElementById("next-view").style.display = "none";
    show("xr-note", `no 3D view (${error}): status only; run make setup where operator-host runs`);
    setInterval(() => { if (!page.session) tick(null, null); }, 100);
  }
  setInterval(() => updateBanner(wallMs()), BANNER_CHECK_MS);
}

async function setUp() {
  if (window.innerWidth < 1000) document.getElementById("details").open = false; // the view first
  await loadAvatar();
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
