// Headless-Chromium check of one built book, driven by book/check.py.
// Usage: node check.mjs CONFIG.json   (CONFIG: {chromium, base, pages: [rel paths], shots, out})
// For every page: console errors, uncaught exceptions, failed or >= 400 requests, <table> counts
// (all, inside code-cell outputs, "| a | b |---|" text left unrendered), every plotly slider step and
// dropdown entry clicked with the mouse (the data must change), ipywidget controls counted, machine
// paths in the text, and a full-page screenshot. Writes one JSON report to CONFIG.out.
import { readFileSync, writeFileSync, mkdirSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";

const cfg = JSON.parse(readFileSync(process.argv[2], "utf8"));
const require = createRequire(path.join(cfg.node_modules, "noop.js"));
const puppeteer = require("puppeteer-core");

mkdirSync(cfg.shots, { recursive: true });
const browser = await puppeteer.launch({
  executablePath: cfg.chromium, headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"],
});
const report = [];
for (const rel of cfg.pages) {
  const page = await browser.newPage();
  await page.setViewport({ width: 1280, height: 900 });
  const rec = { page: rel, console_errors: [], failed_requests: [], bytes: 0 };
  page.on("console", (m) => { if (m.type() === "error") rec.console_errors.push(m.text().slice(0, 300)); });
  page.on("pageerror", (e) => rec.console_errors.push(("uncaught: " + (e && e.message)).slice(0, 300)));
  page.on("requestfailed", (r) => rec.failed_requests.push(`${r.url()} (${r.failure()?.errorText})`));
  page.on("response", async (r) => {
    if (r.status() >= 400) rec.failed_requests.push(`${r.url()} (HTTP ${r.status()})`);
    const len = Number(r.headers()["content-length"] || 0);
    rec.bytes += len;
  });
  try {
    await page.goto(cfg.base + rel, { waitUntil: "networkidle0", timeout: 120000 });
  } catch (e) {
    rec.console_errors.push("navigation: " + e.message.slice(0, 200));
  }
  await new Promise((r) => setTimeout(r, 1500));          // MathJax, widget embedding
  // a redirect page (Jupyter Book's index.html) navigates away: requests it had started are aborted
  if (page.url() !== cfg.base + rel) {
    rec.redirected_to = page.url().slice(cfg.base.length);
    rec.failed_requests = rec.failed_requests.filter((f) => !f.endsWith("(net::ERR_ABORTED)"));
  }
  Object.assign(rec, await page.evaluate(() => {
    const main = document.querySelector("main") || document.body;
    const outs = [...main.querySelectorAll(".cell_output")];
    const textTables = [...main.querySelectorAll("p, pre")].filter(
      (e) => /\|\s*:?-{3,}:?\s*\|/.test(e.textContent) && !e.closest(".cell_input, .highlight")).length;
    const w = document.querySelectorAll(
      ".widget-slider, .widget-dropdown, .widget-toggle-buttons, .widget-radio, .widget-checkbox, .jupyter-widgets input").length;
    // machine paths (a build directory, a home) must not show up in any output or text
    const paths = (main.innerText.match(/(?:\/work\/|\/tmp\/|\/root\/|\/home\/[a-z]|[A-Z]:\\Users\\)[^\s"'<>)]*/g) || []);
    return {
      machine_paths: [...new Set(paths)].slice(0, 10),
      tables: main.querySelectorAll("table").length,
      output_tables: outs.reduce((n, o) => n + o.querySelectorAll("table").length, 0),
      sk_tables: main.querySelectorAll("table.sk-table").length,
      text_tables: textTables,
      widget_controls: w,
      plotly_figures: document.querySelectorAll(".js-plotly-plot").length,
      images: [...main.querySelectorAll("img")].filter((i) => !i.complete || i.naturalWidth === 0).map((i) => i.src),
    };
  }));
  // every plotly slider step and dropdown/button entry, moved as a reader would (mouse clicks on the
  // slider rail under each step label, on each menu entry); the figure's data must change each time.
  // Where the control has no clickable element, the step's own method and args go through Plotly.
  rec.controls = [];
  const figs = await page.$$(".js-plotly-plot");
  const sig = (gd) => gd.evaluate((g) => JSON.stringify(g.data || []));
  const settle = () => new Promise((r) => setTimeout(r, 150));
  for (const [fi, gd] of figs.entries()) {
    const groups = await gd.evaluate((g) => {
      const lay = g.layout || {};
      return [...(lay.sliders || []).map((s, i) => ({ kind: "slider", i, n: (s.steps || []).length, active: s.active || 0 })),
              ...(lay.updatemenus || []).map((m, i) => ({ kind: m.type === "buttons" ? "buttons" : "dropdown", i,
                                                           n: (m.buttons || []).length, active: m.active || 0 }))];
    });
    for (const g of groups) {
      const res = { figure: fi, kind: g.kind, index: g.i, steps: g.n, changed: 0, unchanged: [], errors: [], by: "mouse" };
      let before = await sig(gd);
      for (let k = 0; k < g.n; k++) {
        if (k === g.active) continue;
        try {
          const target = await gd.evaluate(async (el, g, k) => {
            el.scrollIntoView({ block: "center" });
            await new Promise((r) => setTimeout(r, 50));
            const box = (e) => { const r = e.getBoundingClientRect(); return { x: r.x + r.width / 2, y: r.y + r.height / 2 }; };
            // plotly binds each drawn slider / menu group to its options (d3 __data__._index = layout index);
            // sliders it does not draw (a single step) have no group
            const group = (cls) => [...el.querySelectorAll(cls)].find((x) => x.__data__ && x.__data__._index === g.i);
            if (g.kind === "slider") {
              const grp = group(".slider-group");
              const rail = grp && grp.querySelector(".slider-rail-touch-rect");
              let marks = grp ? grp.querySelectorAll(".slider-tick-rect") : [];
              if (marks.length !== g.n && grp) marks = grp.querySelectorAll(".slider-label-group");
              if (rail && marks.length === g.n) return [{ x: box(marks[k]).x, y: box(rail).y }];
              return null;
            }
            const menu = group(".updatemenu-header-group");
            if (!menu) return null;
            if (g.kind === "buttons") {
              const b = menu.querySelectorAll(".updatemenu-button")[k];
              return b ? [box(b)] : null;
            }
            const head = menu.querySelector(".updatemenu-header");
            return head ? [box(head), { entry: k }] : null;
          }, g, k);
          if (target === null) {                      // no clickable element: apply the step through Plotly
            res.by = "plotly api";
            await gd.evaluate(async (el, g, k) => {
              const P = window.Plotly;
              if (!P) throw new Error("window.Plotly is undefined");
              const lay = el.layout;
              const st = g.kind === "slider" ? lay.sliders[g.i].steps[k] : lay.updatemenus[g.i].buttons[k];
              if (st.method === "skip") return;
              if (st.method === "animate") await P.animate(el, ...(st.args || []));
              else await P[st.method](el, ...(st.args || []));
            }, g, k);
          } else {
            // the reader must be able to reach the control: nothing (a sidebar, the viewport edge) on top
            const cover = await gd.evaluate((el, x, y) => {
              const hit = document.elementFromPoint(x, y);
              if (hit && el.contains(hit)) return null;
              return hit ? `${hit.tagName.toLowerCase()}.${String(hit.className.baseVal ?? hit.className).split(" ")[0]}` : "outside the viewport";
            }, target[0].x, target[0].y);
            if (cover) throw new Error(`not clickable at (${Math.round(target[0].x)}, ${Math.round(target[0].y)}): covered by ${cover} (figure wider than the text column?)`);
            await page.mouse.click(target[0].x, target[0].y);
            if (target[1]) {                          // a dropdown: now click entry k of the open menu
              await settle();
              const entry = await gd.evaluate((el, i, k) => {
                const m = el.querySelector(".updatemenu-dropdown-button-group");   // the open menu's entries
                const b = m && m.querySelectorAll(".updatemenu-dropdown-button")[k];
                if (!b) return null;
                const r = b.getBoundingClientRect();
                return { x: r.x + r.width / 2, y: r.y + r.height / 2 };
              }, g.i, k);
              if (!entry) throw new Error("dropdown entry not found after opening the menu");
              await page.mouse.click(entry.x, entry.y);
            }
          }
          await settle();
          const after = await sig(gd);
          if (after !== before) res.changed += 1; else res.unchanged.push(k);
          before = after;
        } catch (e) { res.errors.push(`step ${k}: ${e.message}`.slice(0, 200)); }
      }
      rec.controls.push(res);
    }
  }
  // the scorecard's controls (_static/softkoop-scorecard.js): each verdict filter shows exactly its rows,
  // and a chapter's fold button hides its tables
  if (await page.$(".sk-scorecard-controls")) {
    rec.scorecard = await page.evaluate(async () => {
      const out = { sections: document.querySelectorAll("button.sk-fold").length, filters: {}, fold_hides: false };
      const rows = [...document.querySelectorAll("table.sk-table tbody tr[data-verdict]")];
      for (const b of document.querySelectorAll(".sk-scorecard-controls button[data-kind]")) {
        b.click();
        await new Promise((r) => setTimeout(r, 50));
        const k = b.dataset.kind;
        const want = (tr) => k === "all" || tr.dataset.verdict === k || (k === "none" && tr.dataset.verdict === "far");
        const visible = rows.filter((tr) => tr.offsetParent !== null);
        out.filters[k] = { expected: rows.filter(want).length, shown: visible.length,
                           wrong: visible.filter((tr) => !want(tr)).length };
      }
      document.querySelector(".sk-scorecard-controls button[data-kind=all]").click();
      const fold = document.querySelector("button.sk-fold");
      if (fold) {
        const t = fold.closest("section").querySelector("table.sk-table");
        fold.click();
        out.fold_hides = !!t && t.offsetParent === null;
        fold.click();
        out.unfold_shows = !!t && t.offsetParent !== null;
      }
      return out;
    });
  }
  const shot = path.join(cfg.shots, rel.replace(/[\\/]/g, "__").replace(/\.html$/, ".png"));
  try {
    // captureBeyondViewport: true renders the theme's sticky sidebars out of place: the article is
    // shifted about 330 px left, off the image. false makes puppeteer resize the viewport to the page.
    await page.screenshot({ path: shot, fullPage: true, captureBeyondViewport: false });
    rec.screenshot = shot;
  } catch (e) { rec.screenshot = null; rec.console_errors.push("screenshot: " + e.message.slice(0, 120)); }
  report.push(rec);
  await page.close();
}
await browser.close();
writeFileSync(cfg.out, JSON.stringify(report, null, 1));
