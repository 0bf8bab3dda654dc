// Live-widget check in JupyterLab, driven by book/lab.py --check.
// Usage: node lab.mjs CONFIG.json   (CONFIG: {chromium, base, token, pages: [stems], out, shots, node_modules})
// For every page: open the notebook in JupyterLab (served on loopback), run all cells, wait until the
// kernel is idle with every cell executed, then move one control as a reader would and check that the
// figure changes: an ipywidget slider (keyboard on its handle) or dropdown (a new option) when the page
// has one, else a plotly slider step (the step's own method and args). Writes one JSON report to CONFIG.out.
import { readFileSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import path from "node:path";

const cfg = JSON.parse(readFileSync(process.argv[2], "utf8"));
const require = createRequire(path.join(cfg.node_modules, "noop.js"));
const puppeteer = require("puppeteer-core");
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

const browser = await puppeteer.launch({
  executablePath: cfg.chromium, headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"],
});
const report = [];
for (const stem of cfg.pages) {
  const rec = { page: stem, control: null, changed: false, errors: [], run_s: 0 };
  const page = await browser.newPage();
  await page.setViewport({ width: 1400, height: 1000 });
  page.on("pageerror", (e) => rec.errors.push(("uncaught: " + (e && e.message)).slice(0, 300)));
  try {
    await page.goto(`${cfg.base}lab/tree/${stem}.ipynb?reset&token=${cfg.token}`, { waitUntil: "load", timeout: 120000 });
    // the app (exposed by --LabApp.expose_app_in_browser) with this notebook as the current widget, kernel ready
    await page.waitForFunction((stem) => {
      const app = window.jupyterapp, w = app && app.shell.currentWidget;
      const ctx = w && w.sessionContext;
      return ctx && w.context && w.context.path.endsWith(stem + ".ipynb") && ctx.session && ctx.session.kernel
        && ctx.session.kernel.status === "idle";
    }, { timeout: 180000, polling: 500 }, stem);
    const t0 = Date.now();
    await page.evaluate(() => window.jupyterapp.commands.execute("notebook:run-all-cells"));
    // done: every code cell has an execution count, the kernel is idle, no cell is queued or running
    await page.waitForFunction(() => {
      const w = window.jupyterapp.shell.currentWidget;
      const cells = [...w.content.widgets].filter((c) => c.model.type === "code");
      const done = cells.every((c) => c.model.executionCount !== null || !c.model.sharedModel.getSource().trim());
      const busy = [...document.querySelectorAll(".jp-InputPrompt")].some((p) => p.textContent.includes("*"));
      return done && !busy && w.sessionContext.session.kernel.status === "idle";
    }, { timeout: 900000, polling: 1000 });
    rec.run_s = (Date.now() - t0) / 1000;
    const errs = await page.evaluate(() => [...document.querySelectorAll(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")]
      .map((e) => e.textContent).filter((t) => /Traceback|Error:/.test(t)).map((t) => t.slice(0, 200)));
    rec.errors.push(...errs);
    await page.evaluate(() => window.jupyterapp.commands.execute("notebook:move-cursor-to-last")).catch(() => {});
    await page.waitForFunction(() => document.querySelector(".widget-interact .widget-slider, .widget-interact .widget-dropdown select, .js-plotly-plot"),
                               { timeout: 30000, polling: 500 }).catch(() => {});
    await sleep(1500);
    // the figure next to a control: the interact's output widget, else the plotly figure itself
    const kind = await page.evaluate(() => {
      const box = [...document.querySelectorAll(".widget-interact")].find((b) => b.querySelector(".widget-slider, .widget-dropdown select"));
      if (box) {
        box.scrollIntoView({ block: "center" });
        box.setAttribute("data-sk-live", "1");
        return box.querySelector(".widget-dropdown select") ? "ipywidget dropdown" : "ipywidget slider";
      }
      const plot = [...document.querySelectorAll(".js-plotly-plot")].find((g) => g.layout && (g.layout.sliders || []).length);
      if (plot) { plot.setAttribute("data-sk-live", "1"); plot.scrollIntoView({ block: "center" }); return "plotly slider"; }
      return null;
    });
    rec.control = kind;
    if (!kind) throw new Error("no ipywidget or plotly slider found after running the page");
    const sig = () => page.evaluate(() => {
      const el = document.querySelector("[data-sk-live]");
      if (el.classList.contains("js-plotly-plot")) return JSON.stringify(el.data || []);
      const out = el.querySelector(".widget-output");
      return out ? out.innerHTML : "";
    });
    const before = await sig();
    if (!before) throw new Error("the control's figure is empty before moving it");
    if (kind === "ipywidget dropdown") {
      const sel = await page.$("[data-sk-live] .widget-dropdown select");
      const value = await sel.evaluate((s) => [...s.options].map((o) => o.value).find((v) => v !== s.value));
      await sel.select(value);
    } else if (kind === "ipywidget slider") {
      const handle = await page.$("[data-sk-live] .widget-slider .noUi-handle");
      if (!handle) throw new Error("slider handle not found");
      await handle.focus();
      for (let i = 0; i < 5; i++) await page.keyboard.press("ArrowRight");
    } else {
      await page.evaluate(async () => {
        const el = document.querySelector("[data-sk-live]");
        const s = el.layout.sliders[0], k = ((s.active || 0) + 1) % s.steps.length, st = s.steps[k];
        await window.Plotly[st.method](el, ...(st.args || []));
      });
    }
    const t1 = Date.now();
    while (Date.now() - t1 < 60000) {
      await sleep(500);
      const after = await sig();
      if (after && after !== before) { rec.changed = true; break; }
    }
  } catch (e) {
    rec.errors.push(String(e && e.message || e).slice(0, 300));
  }
  await page.screenshot({ path: path.join(cfg.shots, `${stem}.png`) }).catch(() => {});
  // shut this page's kernel down before the next page (one live kernel at a time)
  await page.evaluate(() => window.jupyterapp.shell.currentWidget.sessionContext.shutdown()).catch(() => {});
  await page.close();
  report.push(rec);
}
await browser.close();
writeFileSync(cfg.out, JSON.stringify(report, null, 1));
