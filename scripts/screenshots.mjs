// Take one screenshot of the Rerun web viewer with headless Debian chromium, once every
// panel of the view has its data; exit 1, naming the panels, if that does not happen in time.
//
// usage: node screenshots.mjs URL OUT.png [--timeout S] [--expect EXPECT.json] [--settle N]
//                             [--width W] [--height H] [--scale F] [--dump DIR]
//
// Readiness is asked of the viewer itself, through the Viewer Control API that Rerun 0.41's
// web viewer exposes on `window._handle` (`viewer_state()`, `viewer_control(request)`: the
// protobuf messages of rerun/v1alpha1/viewer_control.proto, encoded and decoded here by hand):
//
// 1. data: with --expect (written by `scripts/screenshot_logs.py --expect`), the viewer's
//    recording holds every entity of the recording `kflog view` sends and each timeline spans
//    exactly its range (the last row on each timeline has arrived). Missing entities are
//    named by the panels whose contents query would show them. Without --expect (a live
//    session, which has no end to wait for) every panel's contents query shows at least one
//    entity that has arrived. With --expect the page is kept small while the data arrives:
//    the viewer ingests between frames, and a software-rendered frame of the full page takes
//    seconds on a loaded machine (the data arrives about twice as fast). A live session is
//    shown at full size from the start (the only way a live shot was taken here; the live
//    runs that started small ended with the viewer's "unreachable" error, cause not found).
// 2. panels: at the full size (--width x --height points, --scale pixels per point), every
//    visible panel is captured on its own (the API's per-view screenshot) and must show
//    something: drawn pixels over a floor per panel kind (an empty 3D view or plot is blank,
//    an empty bar chart shows only its axes, an empty text log only its header). A panel
//    reporting an error fails too.
// 3. stable: the whole page, captured every 2 s, is the same --settle times in a row (default
//    2; 0 for a live session, whose picture keeps changing), and still the same after the
//    panels were checked.
//
// Until all three hold the page is polled; after --timeout seconds (default 600) the script
// writes what it sees to OUT.failed.png, prints what is missing, panel by panel, and exits 1.
// --dump DIR writes every panel's capture and its measures there (for checking the floors).
import { mkdirSync, readFileSync, writeFileSync } from "node:fs";
import { chromium } from "playwright-core";

function parseArgs(argv) {
  const opts = { timeout: 600, expect: null, settle: 2, width: 1440, height: 900, scale: 4 / 3, dump: null };
  const positional = [];
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (a.startsWith("--")) {
      const key = a.slice(2);
      if (!(key in opts) || i + 1 >= argv.length) usage(`unknown or incomplete option ${a}`);
      const text = key === "expect" || key === "dump";
      opts[key] = text ? argv[++i] : Number(argv[++i]);
      if (!text && !Number.isFinite(opts[key])) usage(`${a} needs a number`);
    } else {
      positional.push(a);
    }
  }
  if (positional.length !== 2) usage("URL and OUT.png are required");
  return { url: positional[0], out: positional[1], ...opts };
}

function usage(why) {
  console.error(`screenshots: ${why}`);
  console.error("usage: node screenshots.mjs URL OUT.png [--timeout S] [--expect EXPECT.json] "
    + "[--settle N] [--width W] [--height H] [--scale F] [--dump DIR]");
  process.exit(2);
}

// --- runs inside the page -----------------------------------------------------------------

// Installs window.__kflog: the few Viewer Control messages this script needs. Field numbers are
// those of rerun/v1alpha1/viewer_control.proto and common.proto in rerun-sdk 0.41.
function installViewerApi() {
  const utf8 = new TextDecoder();
  const enc = new TextEncoder();

  function* fields(b) {
    let p = 0;
    const varint = () => {
      let v = 0n, s = 0n, c;
      do { c = b[p++]; v |= BigInt(c & 127) << s; s += 7n; } while (c >= 128);
      return v;
    };
    while (p < b.length) {
      const tag = Number(varint());
      const f = tag >> 3, w = tag & 7;
      if (w === 0) yield [f, BigInt.asIntN(64, varint())];
      else if (w === 2) { const n = Number(varint()); yield [f, b.subarray(p, p + n)]; p += n; }
      else if (w === 5) { yield [f, b.subarray(p, p + 4)]; p += 4; }
      else if (w === 1) { yield [f, b.subarray(p, p + 8)]; p += 8; }
      else throw new Error(`protobuf wire type ${w}`);
    }
  }
  const varintBytes = (n) => {
    const out = [];
    let v = BigInt(n);
    do { let c = Number(v & 127n); v >>= 7n; if (v) c |= 128; out.push(c); } while (v);
    return out;
  };
  // message(field -> bytes | string | number), in field order
  const message = (...parts) => {
    const out = [];
    for (const [f, value] of parts) {
      if (typeof value === "number") { out.push(...varintBytes(f * 8), ...varintBytes(value)); continue; }
      const bytes = typeof value === "string" ? enc.encode(value) : value;
      out.push(...varintBytes(f * 8 + 2), ...varintBytes(bytes.length), ...bytes);
    }
    return new Uint8Array(out);
  };
  const sub = (b, f) => { for (const [g, v] of fields(b)) if (g === f) return v; return null; };

  function timeline(b) {
    const t = { name: "", start: 0n, end: 0n, hasRange: false };
    for (const [f, v] of fields(b)) {
      if (f === 1) t.name = utf8.decode(sub(v, 1) ?? new Uint8Array());
      if (f === 3) {
        t.hasRange = true;
        for (const [g, x] of fields(v)) { if (g === 1) t.start = x; if (g === 2) t.end = x; }
      }
    }
    return t;
  }

  function state() {
    const s = { active: null, recordings: [], views: [], loading: [] };
    for (const [f, v] of fields(window._handle.viewer_state())) {
      if (f === 2) s.active = utf8.decode(v);
      if (f === 3) {
        const r = { storeId: "", timelines: {} };
        for (const [g, x] of fields(v)) {
          if (g === 1) r.storeId = utf8.decode(x);
          if (g === 2) { const t = timeline(x); r.timelines[t.name] = { start: String(t.start), end: String(t.end), hasRange: t.hasRange }; }
        }
        s.recordings.push(r);
      }
      if (f === 5) {
        const view = { id: "", cls: "", name: "", origin: "", visible: false, reports: [] };
        for (const [g, x] of fields(v)) {
          if (g === 1) view.id = utf8.decode(x);
          if (g === 2) view.cls = utf8.decode(x);
          if (g === 3) view.name = utf8.decode(x);
          if (g === 4) view.origin = utf8.decode(x);
          if (g === 5) view.visible = x === 1n;
          if (g === 6) {
            const rep = {};
            for (const [h, y] of fields(x)) {
              if (h === 1) rep.severity = utf8.decode(y);
              if (h === 2) rep.summary = utf8.decode(y);
            }
            view.reports.push(rep);
          }
        }
        s.views.push(view);
      }
      if (f === 7) s.loading.push(utf8.decode(sub(v, 2) ?? sub(v, 1) ?? new Uint8Array()));
    }
    return s;
  }

  async function control(field, body) {
    return window._handle.viewer_control(message([field, body]));
  }

  // GetRecordingSchema (7): the entity paths of a recording
  async function entities(storeId) {
    const r = await control(7, message([1, storeId], [3, 1000000]));
    const out = [];
    for (const [g, x] of fields(sub(r, 7) ?? new Uint8Array())) {
      if (g === 2) out.push(utf8.decode(sub(x, 1) ?? new Uint8Array()));
    }
    return out;
  }

  // GetBlueprint (12) of a recording: view id -> its origin and contents queries
  async function viewQueries(storeId) {
    const r = await control(12, message([2, message([1, storeId])]));
    const json = JSON.parse(utf8.decode(sub(sub(r, 12) ?? new Uint8Array(), 2) ?? new Uint8Array()) || "{}");
    const out = {};
    for (const [path, value] of Object.entries(json)) {
      const m = path.match(/^\/view\/([^/]+)(\/ViewContents)?$/);
      if (!m) continue;
      const v = (out[m[1]] ??= { origin: "/", query: ["$origin/**"] });
      if (m[2]) {
        const q = value.ViewContents?.query;
        v.query = Array.isArray(q) ? q : q ? [q] : [];
      } else if (value.ViewBlueprint?.space_origin) {
        v.origin = value.ViewBlueprint.space_origin;
      }
    }
    return out;
  }

  // SaveScreenshot (5) of one view: how much of it is drawn.
  //   ink: share of pixels far (> 40 in a channel) from the view's most common colour,
  //        ignoring the top `skipTop` rows (a text log's header);
  //   colour: share of saturated pixels (max - min channel > 50): plotted series, not axes.
  // (Rerun 0.41 captures a view in points, not device pixels: skipTop is in points.)
  async function viewInk(viewId, skipTop, withPng) {
    const r = await control(5, message([1, viewId]));
    const png = sub(sub(r, 5) ?? new Uint8Array(), 1);
    if (!png || png.length === 0) return { w: 0, h: 0, ink: 0, colour: 0 };
    const bitmap = await createImageBitmap(new Blob([png], { type: "image/png" }));
    const canvas = new OffscreenCanvas(bitmap.width, bitmap.height);
    const ctx = canvas.getContext("2d");
    ctx.drawImage(bitmap, 0, 0);
    const { data, width, height } = ctx.getImageData(0, 0, bitmap.width, bitmap.height);
    const counts = new Map();
    for (let i = 0; i < data.length; i += 4) {
      const key = ((data[i] >> 3) << 10) | ((data[i + 1] >> 3) << 5) | (data[i + 2] >> 3);
      counts.set(key, (counts.get(key) ?? 0) + 1);
    }
    let mode = 0, best = -1;
    for (const [k, n] of counts) if (n > best) { best = n; mode = k; }
    const bg = [((mode >> 10) << 3) + 4, (((mode >> 5) & 31) << 3) + 4, ((mode & 31) << 3) + 4];
    let ink = 0, colour = 0, n = 0;
    for (let y = Math.min(skipTop, height); y < height; y++) {
      for (let x = 0; x < width; x++) {
        const i = 4 * (y * width + x);
        const r0 = data[i], g0 = data[i + 1], b0 = data[i + 2];
        n++;
        if (Math.max(Math.abs(r0 - bg[0]), Math.abs(g0 - bg[1]), Math.abs(b0 - bg[2])) > 40) ink++;
        if (Math.max(r0, g0, b0) - Math.min(r0, g0, b0) > 50) colour++;
      }
    }
    let b64 = null;
    if (withPng) { let t = ""; for (const x of png) t += String.fromCharCode(x); b64 = btoa(t); }
    return { w: width, h: height, ink: n ? ink / n : 0, colour: n ? colour / n : 0, png: b64 };
  }

  window.__kflog = { state, entities, viewQueries, viewInk };
}

// --- runs in node -------------------------------------------------------------------------

// What a panel of each kind must show (shares of its pixels; see viewInk). Measured at
// 1440x900 on an empty view of the repair layout (its blueprint, no data) and on the loaded
// views: empty 3D view and plots 0, empty bar chart 0.0015 ink (its axes), text log without
// rows 0 below its header; loaded 3D view 0.16 ink, plots 0.0039 (the comparison's returns
// of two 2-episode runs) to 0.054 colour, bar chart 0.30 ink, text log 0.14 ink.
const FLOORS = {
  "3D": { ink: 0.02 },
  "2D": { ink: 0.02 },
  TimeSeries: { colour: 0.001 },
  BarChart: { ink: 0.03 },
  TextLog: { ink: 0.01, skipTop: 58 }, // points: below the table header
};
const DEFAULT_FLOOR = { ink: 0.01 };

// Does a Rerun contents query (`$origin/**`, `/a/b/**`, `/a/b`, `- /a/**`) show `path`?
function shows(view, path) {
  let shown = false;
  for (let q of view.query) {
    const exclude = q.startsWith("-");
    q = q.replace(/^[+-]\s*/, "").trim().replace("$origin", view.origin === "/" ? "" : view.origin);
    const hit = q.endsWith("/**")
      ? path === (q.slice(0, -3) || "/") || path.startsWith(q.slice(0, -2)) || q === "/**"
      : path === q;
    if (hit) shown = !exclude;
  }
  return shown;
}

const seconds = (ns, name) => (name === "sim_time" ? `${(Number(ns) / 1e9).toFixed(3)} s` : String(ns));

async function dataProblems(page, expect) {
  const s = await ev(page, () => window.__kflog.state());
  const problems = [];
  const rec = s.recordings.find((r) => r.storeId === s.active) ?? s.recordings[0];
  if (!rec) return { state: s, problems: ["no recording has arrived yet"] };
  if (!expect) { // a live session: every panel has some of its data
    if (!s.views.length) return { state: s, rec, problems: ["no panel yet"] };
    const have = await ev(page, (id) => window.__kflog.entities(id), rec.storeId);
    const queries = await ev(page, (id) => window.__kflog.viewQueries(id), rec.storeId);
    for (const v of s.views) {
      const q = queries[v.id];
      if (q && !have.some((e) => shows(q, e))) {
        problems.push(`panel '${v.name}' (${v.cls}): none of its entities has arrived`);
      }
    }
    return { state: s, rec, problems };
  }
  for (const [name, [start, end]] of Object.entries(expect.timelines)) {
    const got = rec.timelines[name];
    if (!got || !got.hasRange) problems.push(`timeline ${name}: no data yet`);
    else if (BigInt(got.end) < BigInt(end) || BigInt(got.start) > BigInt(start)) {
      problems.push(`timeline ${name}: ${seconds(got.start, name)} to ${seconds(got.end, name)} `
        + `of ${seconds(start, name)} to ${seconds(end, name)} arrived`);
    }
  }
  if (problems.length) return { state: s, rec, problems }; // entities: once the last rows are in
  const have = new Set(await ev(page, (id) => window.__kflog.entities(id), rec.storeId));
  const missing = expect.entities.filter((e) => !have.has(e));
  if (missing.length) {
    const queries = await ev(page, (id) => window.__kflog.viewQueries(id), rec.storeId);
    for (const v of s.views) {
      const q = queries[v.id];
      const lost = q ? missing.filter((e) => shows(q, e)) : [];
      if (lost.length) {
        problems.push(`panel '${v.name}' (${v.cls}): ${lost.length} of its entities not arrived `
          + `(${lost.slice(0, 3).join(", ")}${lost.length > 3 ? ", ..." : ""})`);
      }
    }
    if (!problems.some((p) => p.startsWith("panel"))) {
      problems.push(`${missing.length} entities not arrived (${missing.slice(0, 3).join(", ")})`);
    }
  }
  return { state: s, rec, problems };
}

const offScreen = new Set();

// page.evaluate with the script's deadline: a viewer that crashed (a Rust panic, "unreachable")
// or stopped answering leaves the Viewer Control promise pending for ever
async function ev(page, fn, arg, ms = Math.min(left(), 180000)) {
  let timer;
  const late = new Promise((_, reject) => {
    timer = setTimeout(() => reject(new Error(`the viewer did not answer in ${Math.round(ms / 1000)} s`)),
      Math.max(1000, ms));
  });
  try {
    return await Promise.race([page.evaluate(fn, arg), late]);
  } finally {
    clearTimeout(timer);
  }
}

async function panelProblems(page, views) {
  const problems = [];
  const shown = views.filter((v) => v.visible);
  if (!shown.length) return ["no panel is visible yet"];
  const floors = shown.map((v) => FLOORS[v.cls] ?? DEFAULT_FLOOR);
  // all at once: the viewer answers every pending capture in the same frame
  const measures = await ev(page, (list) => Promise.all(list.map(([id, skip, png]) =>
    window.__kflog.viewInk(id, skip, png).catch((e) => ({ error: String(e.message ?? e) })))),
  shown.map((v, i) => [v.id, floors[i].skipTop ?? 0, Boolean(opts.dump)]));
  shown.forEach((v, i) => {
    for (const r of v.reports) {
      if (r.severity === "error") problems.push(`panel '${v.name}' (${v.cls}) reports an error: ${r.summary}`);
      else log(`panel '${v.name}' warns: ${r.summary}`);
    }
    const m = measures[i], floor = floors[i];
    if (m.error && /not found/.test(m.error)) {
      // `visible` is the view's own flag: a view on a tab behind another is not drawn, so
      // the viewer cannot capture it, and it is not in the picture either
      if (!offScreen.has(v.id)) log(`panel '${v.name}' (${v.cls}) is not on screen (a tab behind another): not checked`);
      offScreen.add(v.id);
      return;
    }
    if (m.error) {
      problems.push(`panel '${v.name}' (${v.cls}): no capture (${m.error})`);
      return;
    }
    if (opts.dump) {
      const name = v.name.replace(/[^\w.-]+/g, "_").slice(0, 60);
      mkdirSync(opts.dump, { recursive: true });
      writeFileSync(`${opts.dump}/${name}.png`, Buffer.from(m.png, "base64"));
      log(`panel '${v.name}' (${v.cls}): ink ${m.ink.toFixed(4)}, colour ${m.colour.toFixed(4)}, ${m.w}x${m.h} px`);
    }
    const short = [];
    if (floor.ink !== undefined && m.ink < floor.ink) short.push(`${(100 * m.ink).toFixed(2)}% drawn, needs ${100 * floor.ink}%`);
    if (floor.colour !== undefined && m.colour < floor.colour) short.push(`${(100 * m.colour).toFixed(2)}% in colour, needs ${100 * floor.colour}%`);
    if (short.length) problems.push(`panel '${v.name}' (${v.cls}) looks empty (${short.join("; ")}, ${m.w}x${m.h} px)`);
  });
  if (shown.every((v) => offScreen.has(v.id))) problems.push("no panel is on screen");
  return problems;
}

const opts = parseArgs(process.argv.slice(2));
const expect = opts.expect ? JSON.parse(readFileSync(opts.expect, "utf8")) : null;
const deadline = Date.now() + 1000 * opts.timeout;
const left = () => Math.max(0, deadline - Date.now());
const log = (msg) => console.error(`screenshots: ${msg}`);

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  headless: true,
  args: [
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
  ],
});
let code = 1;
let page = null;
try {
  // with --expect small while the data arrives (see 1. above), full size once it is in
  const full = { width: opts.width, height: opts.height };
  page = await browser.newPage({
    viewport: expect ? { width: 400, height: 250 } : full, deviceScaleFactor: opts.scale,
  });
  page.on("pageerror", (e) => log(`page error: ${e.message}`));
  // The page asks for web fonts on the internet; there is none here, so fail them fast.
  await page.route(/^https?:\/\/(?!127\.0\.0\.1|localhost)/, (route) => route.abort());
  await page.goto(opts.url, { waitUntil: "load", timeout: left() });
  await page.waitForFunction(() => window._handle !== undefined || document.querySelector("#center_text.visible pre"),
    null, { timeout: left() });
  if (await page.evaluate(() => window._handle === undefined || window._handle.has_panicked())) {
    throw new Error("the viewer did not start (or crashed)");
  }
  await page.evaluate(installViewerApi);
  log(`waiting up to ${opts.timeout} s for every panel of ${opts.url}`);

  let problems = ["not checked yet"];
  let last = null, same = 0, reported = "", loggedAt = 0;
  const started = Date.now();
  while (left() > 0) {
    if (await ev(page, () => window._handle.has_panicked())) {
      throw new Error(`the viewer crashed: ${await ev(page, () => window._handle.panic_message())}`);
    }
    const data = await dataProblems(page, expect);
    problems = data.problems;
    let shot = null;
    if (!problems.length) {
      const size = page.viewportSize();
      if (size.width !== full.width || size.height !== full.height) {
        log(`${((Date.now() - started) / 1000).toFixed(0)} s: the data is in; rendering at ${full.width}x${full.height}`);
        await page.setViewportSize(full);
      }
      shot = await page.screenshot({ timeout: left() });
      same = last && shot.equals(last) ? same + 1 : 0;
      last = shot;
      if (same < opts.settle) problems = [`the picture is still changing (${same} of ${opts.settle} repeats)`];
      else {
        problems = await panelProblems(page, data.state.views);
        // the per-panel captures take seconds each: the picture must not have moved meanwhile
        if (!problems.length && opts.settle > 0 && !(await page.screenshot({ timeout: left() })).equals(shot)) {
          problems = ["the picture changed while the panels were checked"];
          same = 0;
        }
      }
    } else {
      same = 0;
      last = null;
    }
    if (!problems.length) {
      await page.screenshot({ path: opts.out, timeout: left() });
      log(`every panel ready after ${((Date.now() - started) / 1000).toFixed(0)} s; wrote ${opts.out}`);
      code = 0;
      break;
    }
    const now = problems.join("; ");
    if (now !== reported && Date.now() - loggedAt > 15000) { // progress, every 15 s at most
      log(`${((Date.now() - started) / 1000).toFixed(0)} s: ${now}`);
      reported = now;
      loggedAt = Date.now();
    }
    await page.waitForTimeout(Math.min(2000, left()));
  }
  if (code !== 0) {
    const failed = opts.out.replace(/\.png$/, "") + ".failed.png";
    await page.screenshot({ path: failed }).catch(() => {});
    log(`FAILED: not every panel had its data after ${opts.timeout} s (what the page showed: ${failed}):`);
    for (const p of problems) console.error(`  - ${p}`);
  }
} catch (e) {
  let panic = null;
  if (page) {
    panic = await ev(page, () => window._handle?.has_panicked() ? window._handle.panic_message() : null,
      undefined, 10000).catch(() => null);
  }
  log(`FAILED: ${e.message ?? e}${panic ? `; the viewer crashed: ${panic}` : ""}`);
  code = 1;
} finally {
  await browser.close();
}
process.exit(code);
