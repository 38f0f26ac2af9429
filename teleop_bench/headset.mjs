// Opens operator-host's pilot page in headless Chromium, with an emulated Meta Quest 3 (IWER) when
// asked, and then does what it is told, one JSON line at a time on standard input:
//   {"id": 1, "op": "eval", "js": "expression"}            → {"id": 1, "ok": true, "value": ...}
//   {"id": 2, "op": "wait", "js": "expression", "timeout_ms": 30000}   (until it is truthy)
//   {"id": 3, "op": "screenshot", "path": "/tmp/flat.png"}
//   {"id": 4, "op": "close"}
// A failure answers {"id", "ok": false, "error"}. Console errors and page errors are printed as
// {"event": "console_error", "text"}. Usage: node headset.mjs URL [--xr] [--size WxH]
// The test-only IWER is injected by this driver: the page served to real headsets never has it.
import { mkdtempSync, readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { createInterface } from "node:readline";
import { chromium } from "playwright-core";

const require = createRequire(import.meta.url);
const url = process.argv[2];
const xr = process.argv.includes("--xr");
const sizeArg = process.argv[process.argv.indexOf("--size") + 1] || "";
const [width, height] = process.argv.includes("--size") ? sizeArg.split("x").map(Number) : [1280, 720];
const print = (object) => process.stdout.write(JSON.stringify(object) + "\n");

const browser = await chromium.launchPersistentContext(mkdtempSync(join(tmpdir(), "headset-profile-")), {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  viewport: { width, height },
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--ignore-gpu-blocklist",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-background-timer-throttling", "--disable-renderer-backgrounding"],
});
if (xr) {
  const iwer = readFileSync(require.resolve("iwer/build/iwer.min.js"), "utf8");
  await browser.addInitScript({
    content: `${iwer}
window.__device = new IWER.XRDevice(IWER.metaQuest3);
window.__device.installRuntime({ forceInstall: true });`,
  });
}
const tab = browser.pages()[0] || (await browser.newPage());
tab.on("console", (m) => m.type() === "error" && print({ event: "console_error", text: m.text() }));
tab.on("pageerror", (error) => print({ event: "console_error", text: String(error) }));
await tab.goto(url);
print({ event: "ready" });

async function run(command) {
  switch (command.op) {
    case "eval":
      return await tab.evaluate(command.js);
    case "wait":
      await tab.waitForFunction(command.js, null, { timeout: command.timeout_ms || 30000, polling: 20 });
      return true;
    case "screenshot":
      await tab.screenshot({ path: command.path });
      return command.path;
    default:
      throw new Error(`unknown op ${command.op}`);
  }
}

for await (const line of createInterface({ input: process.stdin })) {
  if (!line.trim()) continue;
  const command = JSON.parse(line);
  if (command.op === "close") {
    print({ id: command.id, ok: true, value: null });
    break;
  }
  try {
    print({ id: command.id, ok: true, value: (await run(command)) ?? null });
  } catch (error) {
    print({ id: command.id, ok: false, error: String(error && error.message ? error.message : error) });
  }
}
await browser.close();
process.exit(0); // standard input may still be open: do not wait for it
