// The avatar: the robot (from the sim's own URDF) in its world, drawn with three.js in the headset
// (WebXR) and in a flat browser tab (orbit with the mouse). Every frame draws the newest state,
// extrapolated to the frame's time with its velocity (at most EXTRAPOLATE_MAX_S).
//
// Frames: the wire's world is ENU (z up); three.js and WebXR are y up, forward −z. Everything of
// the world lives under `stage`, whose matrix takes ENU into the tracking frame exactly as
// operator_host/frames.py does (the pilot faces pilot_heading_rad), then scales and places it for
// the viewpoint: chase (the vehicle ahead of and below the pilot, following its position, never its
// attitude), miniature (the whole world at 1:10 on a table) and onboard (chase, with the robot's
// nose camera on a panel in view).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { XRControllerModelFactory } from "three/addons/webxr/XRControllerModelFactory.js";
import URDFLoader from "urdf-loader";
import { clutchText, tick, wallMs } from "./app.js";
import { Hud } from "./hud.js";

const EXTRAPOLATE_MAX_S = 0.05;
const VIEWS = ["chase", "miniature", "onboard"];
const CHASE_ANCHOR = new THREE.Vector3(0, 1.0, -1.6); // where the vehicle appears, tracking frame, m
const MINIATURE_SCALE = 0.1;
const TABLE_TOP = new THREE.Vector3(0, 0.8, -0.75); // the miniature's table, tracking frame, m
const FENCE_NEAR_M = 2.0;
const ARM_JOINTS = ["arm_yaw", "arm_pitch", "wrist"];
const FINGER_JOINTS = ["finger_left", "finger_right"];
const VIEW_BUTTON = 3; // xr-standard: thumbstick press (right hand) cycles the viewpoint
const SKY = 0x9fc4e8;

// ENU → tracking-frame rotation for a pilot facing heading h (the inverse of frames.tracking_to_enu).
export function enuToTracking(headingRad) {
  const c = Math.cos(headingRad), s = Math.sin(headingRad);
  return new THREE.Matrix4().set(s, -c, 0, 0, 0, 0, 1, 0, -c, -s, 0, 0, 0, 0, 0, 1);
}

function colour(rgb) {
  return new THREE.Color(rgb[0] / 255, rgb[1] / 255, rgb[2] / 255);
}

function bodyMesh(body) {
  const [a, b, c] = body.size_m;
  const geometry = body.shape === "cylinder"
    ? new THREE.CylinderGeometry(a / 2, a / 2, c, 32).rotateX(Math.PI / 2) // three's axis y → ENU z
    : new THREE.BoxGeometry(a, b, c);
  const mesh = new THREE.Mesh(geometry, new THREE.MeshLambertMaterial({ color: colour(body.color_rgb) }));
  mesh.position.fromArray(body.position_enu_m);
  mesh.rotation.z = body.yaw_rad;
  mesh.name = body.name;
  return mesh;
}

function zoneMesh(zone) {
  const mesh = new THREE.Mesh(
    new THREE.BoxGeometry(...zone.size_m),
    new THREE.MeshBasicMaterial({ color: colour(zone.color_rgb), transparent: true, opacity: 0.35, depthWrite: false }),
  );
  mesh.position.fromArray(zone.center_enu_m);
  mesh.name = zone.name;
  return mesh;
}

// Pose extrapolated by dt: position with the velocity, attitude with the body rates.
const _dq = new THREE.Quaternion();
const _axis = new THREE.Vector3();
export function extrapolatePose(pose, dtS, position, quaternion) {
  const v = pose.velocity_enu_mps;
  position.set(pose.position_enu_m[0] + v[0] * dtS, pose.position_enu_m[1] + v[1] * dtS,
               pose.position_enu_m[2] + v[2] * dtS);
  const q = pose.orientation_xyzw;
  quaternion.set(q[0], q[1], q[2], q[3]).normalize();
  const w = pose.angular_velocity_flu_rps;
  const rate = Math.hypot(w[0], w[1], w[2]);
  if (rate * dtS > 1e-9) {
    _dq.setFromAxisAngle(_axis.set(w[0] / rate, w[1] / rate, w[2] / rate), rate * dtS);
    quaternion.multiply(_dq); // body rates: rotate in the body frame
  }
}

class Avatar {
  constructor(canvas, page) {
    this.page = page;
    this.view = "chase";
    this.extrapolate = true;
    this.latest = {}; // key → newest message
    this.robot = null;
    this.ghost = null;
    this.objects = new Map();
    this.stats = { agesMs: [], frameMs: [], arrivalMs: [], lastFrameMs: null, drawn: 0 };
    this.drawnWith = null;
    this.haptics = [];
    const options = new URLSearchParams(location.search);
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: options.get("antialias") !== "0" });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.setSize(window.innerWidth, window.innerHeight, false);
    this.renderer.xr.enabled = true;
    this.renderer.xr.setReferenceSpaceType("local-floor");
    // ?xr-scale=0.5: fewer pixels per eye, for a device (or a software renderer) short of fill rate.
    const xrScale = Number(new URLSearchParams(location.search).get("xr-scale"));
    if (xrScale > 0 && xrScale <= 1) this.renderer.xr.setFramebufferScaleFactor(xrScale);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(SKY);
    this.camera = new THREE.PerspectiveCamera(60, window.innerWidth / window.innerHeight, 0.02, 500);
    this.camera.position.set(-2.5, 2.2, 3.0);
    this.scene.add(this.camera);
    this.orbit = new OrbitControls(this.camera, canvas);
    this.orbit.target.set(0, 1, 0);
    this.orbit.update();
    this.stage = new THREE.Group();
    this.stage.matrixAutoUpdate = false;
    this.scene.add(this.stage);
    this.world = new THREE.Group();
    this.stage.add(this.world);
    this.addLightsAndGround();
    this.addAids();
    this.addControllers();
    this.hud = new Hud();
    this.addBannerAndPanel();
    window.addEventListener("resize", () => this.resize());
    this.renderer.setAnimationLoop((time, frame) => this.frame(frame));
  }

  addLightsAndGround() {
    this.scene.add(new THREE.HemisphereLight(0xdfefff, 0x556644, 2.2));
    const sun = new THREE.DirectionalLight(0xffffff, 1.8);
    sun.position.set(3, 10, 4);
    this.scene.add(sun);
    // The ground: 200 m around the origin, or (in the miniature) just the world's own extent.
    this.ground = new THREE.Group();
    const plane = new THREE.Mesh(new THREE.PlaneGeometry(200, 200), new THREE.MeshBasicMaterial({ color: 0x7a8c68 }));
    plane.position.z = -0.002;
    const grid = new THREE.GridHelper(200, 200, 0x2b3a2b, 0x56664c); // 1 m squares
    grid.rotation.x = Math.PI / 2; // three's xz plane → ENU xy
    this.ground.add(plane, grid);
    this.stage.add(this.ground);
  }

  addAids() {
    // A drop line and a shadow disc under the vehicle: height reads at a glance.
    this.dropLine = new THREE.Line(
      new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]),
      new THREE.LineBasicMaterial({ color: 0x202020 }),
    );
    this.shadow = new THREE.Mesh(
      new THREE.CircleGeometry(0.3, 32),
      new THREE.MeshBasicMaterial({ color: 0x000000, transparent: true, opacity: 0.35, depthWrite: false }),
    );
    this.shadow.position.z = 0.003;
    this.stage.add(this.dropLine, this.shadow);
    this.fence = new THREE.Mesh(
      new THREE.BoxGeometry(1, 1, 1),
      new THREE.MeshBasicMaterial({ color: 0xff3030, transparent: true, opacity: 0.18, side: THREE.DoubleSide,
                                    depthWrite: false }),
    );
    this.fence.visible = false;
    this.stage.add(this.fence);
    this.ghostMaterial = new THREE.MeshBasicMaterial({ color: 0x40e0ff, transparent: true, opacity: 0.3, depthWrite: false });
    this.table = new THREE.Mesh(new THREE.BoxGeometry(1.5, 0.04, 1.4), new THREE.MeshLambertMaterial({ color: 0x6b4a2b }));
    this.table.position.copy(TABLE_TOP).add(new THREE.Vector3(0, -0.021, 0));
    this.table.visible = false;
    this.scene.add(this.table);
  }

  addControllers() {
    const factory = new XRControllerModelFactory();
    factory.setPath("/vendor/input-profiles"); // the installed models: never the CDN
    this.grips = {};
    this.rays = {};
    for (const index of [0, 1]) {
      const ray = this.renderer.xr.getController(index);
      const grip = this.renderer.xr.getControllerGrip(index);
      grip.add(factory.createControllerModel(grip));
      const line = new THREE.Line(
        new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(0, 0, 0), new THREE.Vector3(0, 0, -0.3)]),
        new THREE.LineBasicMaterial({ color: 0xffffff }),
      );
      ray.add(line);
      for (const group of [ray, grip]) {
        group.addEventListener("connected", (event) => {
          const side = event.data.handedness;
          if (group === ray) this.rays[side] = ray; else this.grips[side] = grip;
          if (group === grip && side === "left") grip.add(this.hud.mesh);
        });
      }
      this.scene.add(ray, grip);
    }
    this.latch = new THREE.Mesh(new THREE.SphereGeometry(0.015, 16, 12), new THREE.MeshBasicMaterial({ color: 0xffd000 }));
    this.latchLine = new THREE.Line(
      new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(), new THREE.Vector3()]),
      new THREE.LineBasicMaterial({ color: 0xffd000 }),
    );
    this.latch.visible = this.latchLine.visible = false;
    this.scene.add(this.latch, this.latchLine);
  }

  addBannerAndPanel() {
    // Fixed in view (children of the camera, which follows the head in the headset).
    this.bannerCanvas = document.createElement("canvas");
    this.bannerCanvas.width = 512;
    this.bannerCanvas.height = 96;
    this.bannerTexture = new THREE.CanvasTexture(this.bannerCanvas);
    this.bannerMesh = new THREE.Mesh(new THREE.PlaneGeometry(0.4, 0.075),
                                     new THREE.MeshBasicMaterial({ map: this.bannerTexture, depthTest: false }));
    this.bannerMesh.position.set(0, 0.12, -0.6);
    this.bannerMesh.renderOrder = 10;
    this.bannerMesh.visible = false;
    this.camera.add(this.bannerMesh);
    this.onboardTarget = new THREE.WebGLRenderTarget(480, 270);
    this.onboardPanel = new THREE.Mesh(new THREE.PlaneGeometry(0.24, 0.135),
                                       new THREE.MeshBasicMaterial({ map: this.onboardTarget.texture }));
    this.onboardPanel.position.set(0.2, -0.16, -0.6); // lower right, clear of the vehicle ahead
    this.onboardPanel.visible = false;
    this.camera.add(this.onboardPanel);
    this.onboardCamera = new THREE.PerspectiveCamera(70, 16 / 9, 0.05, 300);
  }

  resize() {
    this.camera.aspect = window.innerWidth / window.innerHeight;
    this.camera.updateProjectionMatrix();
    this.renderer.setSize(window.innerWidth, window.innerHeight, false);
  }

  receive(key, message, arrivedMs) {
    this.latest[key] = message;
    if (key === "vehicle/pose") this.stats.arrivalMs.push(arrivedMs - message.header.stamp_ns / 1e6 - this.page.offsetMs);
    if (key === "vehicle/model") this.buildRobot(message);
    else if (key === "world/description") this.buildWorld(message);
  }

  buildRobot(model) {
    for (const old of [this.robot, this.ghost]) if (old) old.removeFromParent();
    const robot = new URDFLoader().parse(model.urdf_xml);
    this.robot = robot;
    this.ghost = robot.clone(true);
    this.ghost.traverse((node) => { if (node.isMesh) node.material = this.ghostMaterial; });
    this.ghost.visible = false;
    this.stage.add(robot, this.ghost);
    // The nose camera looks along body x (forward), level with the base: three cameras look −z, y up.
    this.onboardCamera.position.set(0.2, 0, -0.05);
    this.onboardCamera.quaternion.setFromRotationMatrix(
      new THREE.Matrix4().makeBasis(new THREE.Vector3(0, -1, 0), new THREE.Vector3(0, 0, 1), new THREE.Vector3(-1, 0, 0)));
    robot.add(this.onboardCamera);
  }

  buildWorld(description) {
    this.world.clear();
    this.objects.clear();
    const box = new THREE.Box3();
    for (const body of description.bodies) {
      const mesh = bodyMesh(body);
      this.world.add(mesh);
      if (body.mass_kg > 0) this.objects.set(body.name, mesh);
      box.expandByObject(mesh);
    }
    for (const zone of description.zones) this.world.add(zoneMesh(zone));
    this.worldCentre = box.isEmpty() ? new THREE.Vector3() : box.getCenter(new THREE.Vector3()).setZ(0);
    this.worldSize = box.isEmpty() ? 20 : Math.max(...box.getSize(new THREE.Vector3()).toArray().slice(0, 2));
  }

  nextView() {
    this.view = VIEWS[(VIEWS.indexOf(this.view) + 1) % VIEWS.length];
    return this.view;
  }

  settings() {
    const status = this.page.status;
    return (status && status.settings) || {};
  }

  // --- one frame ---------------------------------------------------------------------------
  frame(xrFrame) {
    const nowMs = tick(xrFrame, xrFrame ? this.renderer.xr.getReferenceSpace() : null);
    const stats = this.stats;
    if (stats.lastFrameMs !== null) stats.frameMs.push(nowMs - stats.lastFrameMs);
    stats.lastFrameMs = nowMs;
    if (xrFrame) this.readButtons(xrFrame);
    this.placeStage(xrFrame !== undefined && xrFrame !== null);
    this.drawState(nowMs);
    this.drawAids();
    this.hud.draw(this.hudLines(), this.page.banner);
    this.drawBanner(Boolean(xrFrame));
    if (this.view === "onboard" && this.robot) this.renderOnboard();
    this.renderer.render(this.scene, this.camera);
    if (this.captureRequest && xrFrame) this.capture(xrFrame);
    stats.drawn += 1;
    this.trimStats();
  }

  trimStats() {
    for (const list of [this.stats.agesMs, this.stats.frameMs, this.stats.arrivalMs]) {
      if (list.length > 20000) list.splice(0, 10000);
    }
  }

  placeStage(inXR) {
    const settings = this.settings();
    const rotation = enuToTracking(settings.pilot_heading_rad || 0);
    const pose = this.latest["vehicle/pose"];
    const matrix = this.stage.matrix;
    const miniature = inXR && this.view === "miniature";
    this.table.visible = miniature;
    this.ground.scale.setScalar(miniature ? (this.worldSize || 20) * 1.2 / 200 : 1);
    this.ground.position.copy(miniature && this.worldCentre ? this.worldCentre : new THREE.Vector3());
    if (!inXR) {
      matrix.copy(rotation); // the world's origin at the tracking origin, full size
      this.followWithOrbit(rotation);
    } else if (this.view === "miniature") {
      const centre = (this.worldCentre || new THREE.Vector3()).clone().applyMatrix4(rotation).multiplyScalar(MINIATURE_SCALE);
      matrix.copy(rotation).premultiply(new THREE.Matrix4().makeScale(MINIATURE_SCALE, MINIATURE_SCALE, MINIATURE_SCALE));
      matrix.setPosition(TABLE_TOP.clone().sub(centre));
    } else {
      const vehicle = pose ? new THREE.Vector3().fromArray(pose.position_enu_m).applyMatrix4(rotation) : new THREE.Vector3();
      matrix.copy(rotation).setPosition(CHASE_ANCHOR.clone().sub(vehicle));
    }
    this.stage.matrixWorldNeedsUpdate = true;
  }

  followWithOrbit(rotation) {
    // The flat view orbits around the vehicle and follows it, keeping the user's angle and distance.
    const pose = this.latest["vehicle/pose"];
    if (!pose) return;
    const target = new THREE.Vector3().fromArray(pose.position_enu_m).applyMatrix4(rotation);
    if (this.view === "miniature") target.set(0, 0, 0);
    const shift = target.clone().sub(this.orbit.target);
    this.camera.position.add(shift);
    this.orbit.target.copy(target);
    this.orbit.update();
  }

  drawState(nowMs) {
    const pose = this.latest["vehicle/pose"];
    const joints = this.latest["arm/joints"];
    const robot = this.robot;
    if (!robot || !pose) return;
    const publishedMs = pose.header.stamp_ns / 1e6 + this.page.offsetMs;
    const ageMs = nowMs - publishedMs;
    const dtS = this.extrapolate ? Math.min(Math.max(ageMs / 1000, 0), EXTRAPOLATE_MAX_S) : 0;
    extrapolatePose(pose, dtS, robot.position, robot.quaternion);
    if (joints) {
      const jointDtS = this.extrapolate
        ? Math.min(Math.max((nowMs - joints.header.stamp_ns / 1e6 - this.page.offsetMs) / 1000, 0), EXTRAPOLATE_MAX_S) : 0;
      ARM_JOINTS.forEach((name, i) => robot.setJointValue(name, joints.positions_rad[i] + joints.velocities_rps[i] * jointDtS));
      FINGER_JOINTS.forEach((name, i) => robot.setJointValue(name, joints.finger_positions_m[i]));
    }
    const objects = this.latest["world/objects"];
    if (objects) {
      for (const object of objects.objects) {
        const mesh = this.objects.get(object.name);
        if (!mesh) continue;
        mesh.position.fromArray(object.position_enu_m);
        const q = object.orientation_xyzw;
        mesh.quaternion.set(q[0], q[1], q[2], q[3]);
      }
    }
    this.stats.agesMs.push(ageMs);
    this.drawnWith = { pose, joints, extrapolated_s: dtS, age_ms: ageMs, frame_ms: nowMs };
    if (this.stats.drawn % 10 === 0) document.getElementById("age").textContent = `${ageMs.toFixed(1)} ms`;
  }

  drawAids() {
    const robot = this.robot;
    const status = this.page.status;
    if (!robot) return;
    const p = robot.position;
    this.dropLine.geometry.setFromPoints([p.clone(), new THREE.Vector3(p.x, p.y, 0)]);
    this.shadow.position.set(p.x, p.y, 0.003);
    const setpoint = status && status.streaming ? status.setpoint_enu_m : null;
    this.ghost.visible = Boolean(setpoint);
    if (setpoint) {
      this.ghost.position.fromArray(setpoint);
      this.ghost.quaternion.setFromAxisAngle(new THREE.Vector3(0, 0, 1), status.setpoint_yaw_rad);
      for (const name of [...ARM_JOINTS, ...FINGER_JOINTS]) {
        if (robot.joints[name]) this.ghost.setJointValue(name, robot.joints[name].angle);
      }
    }
    this.drawFence(p);
    this.drawLatch(status);
  }

  drawFence(p) {
    const settings = this.settings();
    const low = settings.geofence_min_enu_m, high = settings.geofence_max_enu_m;
    if (!low || !high) return;
    const distance = Math.min(p.x - low[0], high[0] - p.x, p.y - low[1], high[1] - p.y, high[2] - p.z);
    this.fence.visible = distance < FENCE_NEAR_M;
    this.fence.scale.set(high[0] - low[0], high[1] - low[1], high[2]);
    this.fence.position.set((high[0] + low[0]) / 2, (high[1] + low[1]) / 2, high[2] / 2);
  }

  drawLatch(status) {
    const latch = status && status.clutched ? status.latch_tracking_m : null;
    const ray = this.rays.right;
    this.latch.visible = this.latchLine.visible = Boolean(latch && ray);
    if (latch && ray) {
      this.latch.position.fromArray(latch);
      this.latchLine.geometry.setFromPoints([this.latch.position.clone(), ray.position.clone()]);
    }
  }

  hudLines() {
    const page = this.page;
    const status = page.status;
    const vehicle = page.vehicleStatus;
    const age = this.drawnWith ? `${this.drawnWith.age_ms.toFixed(0)} ms` : "–";
    const vehicleRejected = vehicle ? Object.values(vehicle.rejected).reduce((a, b) => a + b, 0) : 0;
    return [
      ["link", page.banner || "live"],
      ["mode", status ? status.mode || "–" : "–"],
      ["failsafe", status ? status.failsafe || "–" : "–"],
      ["setpoints", status ? (status.streaming ? "streaming" : status.setpoints_blocked || "not streaming") : "–"],
      ["clutch", clutchText(status)],
      ["hands", status && status.tracking ? `L ${status.tracking.left}, R ${status.tracking.right}` : "–"],
      ["gripper", status ? (status.gripper_closed ? "closed" : "open") : "–"],
      ["state age", age],
      ["rejected", `${vehicleRejected} vehicle / ${status && status.input ? status.input.rejected : 0} page`],
      ["view", this.view],
    ];
  }

  drawBanner(inXR) {
    const text = this.page.banner;
    this.bannerMesh.visible = Boolean(text) && inXR; // the flat view has its own, on the page
    if (text === this.bannerDrawn) return;
    this.bannerDrawn = text;
    const context = this.bannerCanvas.getContext("2d");
    context.fillStyle = "#c00000";
    context.fillRect(0, 0, 512, 96);
    context.fillStyle = "#ffffff";
    context.font = "bold 64px sans-serif";
    context.textAlign = "center";
    context.textBaseline = "middle";
    context.fillText(text, 256, 50);
    this.bannerTexture.needsUpdate = true;
  }

  renderOnboard() {
    const xr = this.renderer.xr;
    const wasXR = xr.enabled;
    xr.enabled = false; // render the nose camera into its texture, not into the headset's eyes
    this.onboardPanel.visible = false;
    this.renderer.setRenderTarget(this.onboardTarget);
    this.renderer.render(this.scene, this.onboardCamera);
    this.renderer.setRenderTarget(null);
    xr.enabled = wasXR;
    this.onboardPanel.visible = true;
  }

  // --- the headset's buttons and haptics --------------------------------------------------------
  readButtons(frame) {
    for (const source of frame.session.inputSources) {
      if (source.handedness !== "right" || !source.gamepad) continue;
      const pressed = Boolean(source.gamepad.buttons[VIEW_BUTTON] && source.gamepad.buttons[VIEW_BUTTON].pressed);
      if (pressed && !this.viewPressed) this.nextView();
      this.viewPressed = pressed;
    }
    if (this.view !== "onboard") this.onboardPanel.visible = false;
    this.pulseOnChanges(frame);
  }

  pulseOnChanges(frame) {
    const status = this.page.status;
    if (!status) return;
    const clutched = Boolean(status.clutched);
    if (this.wasClutched !== undefined && clutched !== this.wasClutched) this.pulse(frame, "right", clutched ? 0.6 : 0.3, 60, clutched ? "clutch engaged" : "clutch released");
    this.wasClutched = clutched;
    for (const side of ["left", "right"]) {
      const tracking = status.tracking ? status.tracking[side] : "ok";
      const before = this.tracking ? this.tracking[side] : "ok";
      if (before === "ok" && tracking !== "ok" && tracking !== "no input") this.pulse(frame, side, 1.0, 250, `${side} tracking ${tracking}`);
    }
    this.tracking = status.tracking;
  }

  pulse(frame, side, intensity, durationMs, why) {
    this.haptics.push({ side, why, intensity, duration_ms: durationMs, time_ms: wallMs() });
    for (const source of frame.session.inputSources) {
      const actuator = source.handedness === side && source.gamepad && source.gamepad.hapticActuators
        ? source.gamepad.hapticActuators[0] : null;
      if (actuator && actuator.pulse) actuator.pulse(intensity, durationMs);
    }
  }

  async enterVR(session) {
    await this.renderer.xr.setSession(session);
  }

  // --- hooks for tests and the benchmark (window.__avatar) ----------------------------------------
  // The world transform (ENU, under the stage) of the base and of every URDF link, as drawn.
  linkTransforms() {
    const out = {};
    if (!this.robot) return out;
    this.scene.updateMatrixWorld(true);
    const toEnu = this.stage.matrixWorld.clone().invert();
    const position = new THREE.Vector3(), quaternion = new THREE.Quaternion(), scale = new THREE.Vector3();
    for (const [name, link] of Object.entries(this.robot.links)) {
      link.matrixWorld.clone().premultiply(toEnu).decompose(position, quaternion, scale);
      out[name] = { position_enu_m: position.toArray(), orientation_xyzw: quaternion.toArray() };
    }
    return out;
  }

  // Where an ENU point lands on the flat view's canvas, in CSS pixels.
  projectFlat(enu) {
    this.scene.updateMatrixWorld(true);
    const point = new THREE.Vector3().fromArray(enu).applyMatrix4(this.stage.matrixWorld).project(this.camera);
    const rect = this.renderer.domElement.getBoundingClientRect();
    return [(point.x + 1) / 2 * rect.width, (1 - point.y) / 2 * rect.height];
  }

  // The next headset frame as drawn into the left eye, and where an ENU point lands in it (pixels).
  captureXR(enu) {
    return new Promise((resolve) => { this.captureRequest = { enu, resolve }; });
  }

  capture(frame) {
    const { enu, resolve } = this.captureRequest;
    this.captureRequest = null;
    const gl = this.renderer.getContext();
    const layer = frame.session.renderState.baseLayer;
    const eye = this.renderer.xr.getCamera().cameras[0];
    const viewport = layer.getViewport(frame.getViewerPose(this.renderer.xr.getReferenceSpace()).views[0]);
    const { width, height } = viewport;
    const pixels = new Uint8Array(width * height * 4);
    gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
    gl.readPixels(viewport.x, viewport.y, width, height, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    const canvas = document.createElement("canvas");
    canvas.width = width;
    canvas.height = height;
    const context = canvas.getContext("2d");
    const image = context.createImageData(width, height);
    for (let row = 0; row < height; row++) { // GL rows run bottom-up
      image.data.set(pixels.subarray((height - 1 - row) * width * 4, (height - row) * width * 4), row * width * 4);
    }
    context.putImageData(image, 0, 0);
    const point = new THREE.Vector3().fromArray(enu).applyMatrix4(this.stage.matrixWorld).project(eye);
    resolve({ png: canvas.toDataURL("image/png"), width, height,
              pixel: [(point.x + 1) / 2 * width, (1 - point.y) / 2 * height] });
  }
}

export function createAvatar(canvas, page) {
  const avatar = new Avatar(canvas, page);
  window.__avatar = avatar;
  return avatar;
}
