// Runs the HTML report's plot script against a minimal stand-in for the browser: a fake uPlot that records
// what it is given, and the page's <details> sections and plot holders, as the test writes them to stdin.
// Prints a JSON summary of what was built and of what the linked axes, the wheel and the reset did.
const fs = require("fs");
const input = JSON.parse(fs.readFileSync(0, "utf8"));
const built = [];
class FakePlot {
  constructor(opts, data, holder) {
    this.opts = opts; this.data = data; this.holder = holder;
    this.scales = {x: {min: data[0][0], max: data[0][data[0].length - 1]}};
    this.bbox = {left: 0, top: 0, width: 1000, height: 100};
    this.listeners = {};
    this.over = {addEventListener: (name, fn) => { this.listeners[name] = fn; }};
    built.push(this);
  }
  setScale(key, s) {
    this.scales[key] = {min: s.min, max: s.max};
    for (const h of this.opts.hooks.setScale) h(this, key);
  }
  posToVal(px) { return this.scales.x.min + (this.scales.x.max - this.scales.x.min) * px / 1000; }
  setSize() {}
}
function element(tag, attrs, children, text) {
  return {
    tagName: tag.toUpperCase(), attrs: attrs, children: children, textContent: text || "", clientWidth: 900,
    open: "open" in attrs, listeners: {},
    removeAttribute(name) { delete this.attrs[name]; },
    addEventListener(name, fn) { this.listeners[name] = fn; },
    querySelector(sel) { return this.children.find(c => c.tagName === sel.toUpperCase()); },
    querySelectorAll(sel) { return this.children.filter(c => c.attrs.class === "plot" && "data-pending" in c.attrs); },
  };
}
const sections = input.sections.map((s, i) => element("details", {class: "log", id: "log" + i, ...(s.open ? {open: ""} : {})},
  s.plots.map(p => element("div", {class: "plot", "data-pending": ""}, [element("script", {}, [], p)]))));
global.uPlot = FakePlot;
global.devicePixelRatio = 1;
global.ResizeObserver = class { observe() {} };
global.location = {hash: input.hash || ""};
global.window = {addEventListener() {}};
global.document = {
  querySelectorAll: () => sections,
  getElementById: (id) => sections.find(s => s.attrs.id === id),
  addEventListener() {}, removeEventListener() {},
};
eval(fs.readFileSync(input.script, "utf8"));
const before = built.length;
const report = {built: before, titles: built.map(u => u.opts.series.map(s => s.label)),
                groups: built.map(u => u.opts.cursor.sync.key), lengths: built.map(u => u.data.map(d => d.length))};
if (before >= 2) {  // a zoom in one plot moves the other plots of its log
  const [a, b] = built;
  a.setScale("x", {min: 2, max: 3});
  report.linked = [b.scales.x.min, b.scales.x.max];
  a.listeners.wheel({deltaY: -1, offsetX: 500, preventDefault() {}});
  report.wheel = [a.scales.x.min, a.scales.x.max, b.scales.x.min, b.scales.x.max];
  a.listeners.dblclick();
  report.reset = [a.scales.x.min, a.scales.x.max, b.scales.x.min, b.scales.x.max];
}
for (const s of sections) if (!s.open) { s.open = true; s.listeners.toggle(); }  // opening a closed section draws it
report.after_open = built.length;
process.stdout.write(JSON.stringify(report));
