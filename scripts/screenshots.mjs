// Take one screenshot of the Rerun web viewer with headless Debian chromium.
// usage: node scripts/screenshots.mjs URL OUT.png [WAIT_SECONDS]
import { chromium } from "playwright-core";

const [url, out, waitArg] = process.argv.slice(2);
if (!url || !out) {
  console.error("usage: node screenshots.mjs URL OUT.png [WAIT_SECONDS]");
  process.exit(2);
}
const waitMs = 1000 * Number(waitArg ?? 40);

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
try {
  const page = await browser.newPage({ viewport: { width: 1600, height: 900 } });
  page.on("pageerror", (e) => console.error(`page error: ${e.message}`));
  // The page asks for web fonts on the internet; there is none here, so fail them fast.
  await page.route(/^https?:\/\/(?!127\.0\.0\.1|localhost)/, (route) => route.abort());
  await page.goto(url, { waitUntil: "load", timeout: 120000 });
  console.error(`screenshots: waiting ${waitMs / 1000} s for the viewer to render ${url}`);
  await page.waitForTimeout(waitMs);
  await page.screenshot({ path: out });
  console.error(`screenshots: wrote ${out}`);
} finally {
  await browser.close();
}
