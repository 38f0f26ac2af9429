// Test driver: opens operator-host's WebXR page in headless Chromium with an emulated Quest 3
// (IWER, injected by the test only), enters VR, presses A (arm + take off), waits for the
// setpoint stream, then holds the right grip and moves the right controller 0.5 m forward.
// Prints one JSON line per step with its wall-clock time, so the test can read the vehicle's
// pose at those times. Usage: node fly_forward.mjs URL [forward_m]
import { readFileSync } from "node:fs";
import { mkdtempSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, dirname } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
const url = process.argv[2];
const forward = Number(process.argv[3] || "0.5");
const report = (event, extra = {}) =>
  console.log(JSON.stringify({ event, time_ms: Date.now(), ...extra }));

const iwer = readFileSync(join(here, "node_modules/iwer/build/iwer.min.js"), "utf8");
const install = `
window.__device = new IWER.XRDevice(IWER.metaQuest3);
window.__device.installRuntime({ forceInstall: true });`;

const browser = await chromium.launchPersistentContext(mkdtempSync(join(tmpdir(), "webxr-profile-")), {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const timeout = 60000;
try {
  await browser.addInitScript({ content: iwer + install });
  const tab = browser.pages()[0] || (await browser.newPage());
  tab.on("console", (m) => m.type() === "error" && report("console_error", { text: m.text() }));
  await tab.goto(url);
  await tab.waitForSelector("#enter:not([disabled])", { timeout });
  await tab.click("#enter");
  await tab.waitForFunction(() => document.getElementById("xr-note").textContent.startsWith("in VR"), null, { timeout });
  await tab.evaluate(() => __device.controllers.right.position.set(0.2, 1.2, -0.3));
  await tab.waitForFunction(() => page.status && page.status.vehicle_online, null, { timeout });
  report("in_vr", { status: await tab.evaluate(() => page.status) });

  await tab.evaluate(() => __device.controllers.right.updateButtonValue("a-button", 1));
  await tab.waitForFunction(() => page.status && ["takeoff", "flying"].includes(page.status.mode), null, { timeout });
  await tab.evaluate(() => __device.controllers.right.updateButtonValue("a-button", 0));
  await tab.waitForFunction(() => page.status.streaming && page.status.mode === "flying", null, { timeout });
  report("streaming", { status: await tab.evaluate(() => page.status) });

  // A live tracker is never perfectly still: ±0.1 mm of noise, so the operator's frozen-pose
  // check (tracking lost → hold) sees a tracked controller.
  await tab.evaluate(() => {
    let sign = 1;
    window.__jitter = setInterval(() => {
      const p = __device.controllers.right.position;
      p.x += sign * 1e-4;
      sign = -sign;
    }, 30);
  });
  await tab.evaluate(() => __device.controllers.right.updateButtonValue("squeeze", 1));
  await tab.waitForFunction(() => page.status.clutched, null, { timeout });
  const clutched = await tab.evaluate(() => page.status);
  report("clutched", { status: clutched });

  // Forward is -z in WebXR; move like a hand does, over about a second.
  const steps = 25;
  for (let i = 0; i < steps; i++) {
    await tab.evaluate((dz) => { __device.controllers.right.position.z -= dz; }, forward / steps);
    await tab.waitForTimeout(40);
  }
  report("moved", { controller_z: await tab.evaluate(() => __device.controllers.right.position.z) });
  await tab.waitForFunction(
    ([x0, dx]) => Math.abs(page.status.position_enu_m[0] - (x0 + dx)) < 0.05,
    [clutched.position_enu_m[0], forward],
    { timeout },
  );
  report("arrived", { status: await tab.evaluate(() => page.status) });
} finally {
  // The test reads the vehicle's pose, then closes our standard input.
  report("driven");
  await new Promise((resolve) => process.stdin.once("data", resolve).once("end", resolve));
  await browser.close();
}
