// The velopace web app: riders, courses, plans and batches over the API,
// the plan drawn, its exports downloaded, and ride mode speaking the cues.
// Plain DOM calls only (no HTML strings), so nothing the API returns can
// inject markup; no libraries, nothing loaded from elsewhere.
"use strict";

const KEY_STORAGE = "velopace.key";
const SVG_NS = "http://www.w3.org/2000/svg";

// ---------------------------------------------------------------- DOM

/** An element with attributes (`on…` functions become listeners) and children. */
function h(tag, attrs, ...children) {
  return build(document.createElement(tag), attrs, children);
}

/** An SVG element, as `h`. */
function s(tag, attrs, ...children) {
  return build(document.createElementNS(SVG_NS, tag), attrs, children);
}

function build(el, attrs, children) {
  for (const [name, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (name.startsWith("on") && typeof value === "function") el.addEventListener(name.slice(2), value);
    else if (name === "text") el.textContent = value;
    else el.setAttribute(name, value === true ? "" : String(value));
  }
  for (const child of children.flat(Infinity)) {
    if (child === undefined || child === null || child === false) continue;
    el.append(child instanceof Node ? child : String(child));
  }
  return el;
}

function view() { return document.getElementById("view"); }

/** Replaces the main view's content and moves focus to its heading. */
function show(...children) {
  const main = view();
  main.replaceChildren(...children.flat(Infinity).filter((c) => c !== null && c !== undefined && c !== false));
  const heading = main.querySelector("h1");
  if (heading) { heading.setAttribute("tabindex", "-1"); heading.focus({ preventScroll: true }); }
}

let statusTimer = null;

/** A message in the corner: `progress` ones stay until replaced, others fade after 4 s. */
function status(text, progress = false) {
  clearTimeout(statusTimer);
  document.getElementById("status").textContent = text || "";
  if (text && !progress) statusTimer = setTimeout(() => { document.getElementById("status").textContent = ""; }, 4000);
}

/** Shows the page at `hash`: by the hashchange when it changes, at once when it does not. */
function go(hash) {
  if (location.hash === hash) route();
  else location.hash = hash;
}

/** Runs an action of a button outside a form's submit, its error shown in `alert`. */
async function guarded(alert, action) {
  alert.textContent = "";
  try {
    await action();
  } catch (error) {
    alert.textContent = error.message;
    alert.focus();
  }
}

// ---------------------------------------------------------------- numbers

const fmt = {
  km: (m) => (m / 1000).toFixed(m < 10000 ? 2 : 1),
  w: (w) => Math.round(w).toString(),
  kmh: (mps) => (mps * 3.6).toFixed(1),
  time(seconds) {
    const t = Math.round(seconds);
    const hh = Math.floor(t / 3600), mm = Math.floor((t % 3600) / 60), ss = t % 60;
    const two = (n) => n.toString().padStart(2, "0");
    return hh > 0 ? `${hh}:${two(mm)}:${two(ss)}` : `${mm}:${two(ss)}`;
  },
  signed(seconds) {
    const r = Math.round(seconds);
    return (r > 0 ? "+" : r < 0 ? "−" : "±") + fmt.time(Math.abs(r));
  },
  date: (iso) => (iso || "").replace("T", " ").slice(0, 16),
};

/** Linear interpolation of ys at x over ascending xs. */
function interp(xs, ys, x) {
  if (!xs.length) return NaN;
  if (x <= xs[0]) return ys[0];
  const last = xs.length - 1;
  if (x >= xs[last]) return ys[last];
  let lo = 0, hi = last;
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (xs[mid] <= x) lo = mid; else hi = mid; }
  const span = xs[hi] - xs[lo];
  return span > 0 ? ys[lo] + (ys[hi] - ys[lo]) * (x - xs[lo]) / span : ys[hi];
}

/** The item of `rows` (ascending `start_m`) whose span holds `m`. */
function rowAt(rows, m) {
  let lo = 0, hi = rows.length - 1;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (rows[mid].start_m <= m) lo = mid; else hi = mid - 1; }
  return rows[lo];
}

// ---------------------------------------------------------------- API

class Problem extends Error {
  constructor(status, body) {
    super(body.detail || body.title || `HTTP ${status}`);
    this.status = status;
    this.pointer = body.pointer;
    this.body = body;
  }
}

function key() { return localStorage.getItem(KEY_STORAGE); }

/** Calls the API with the stored key; a problem document becomes a `Problem`. */
async function api(method, path, options = {}) {
  const headers = { Authorization: `Bearer ${options.key || key()}` };
  let body;
  if (options.json !== undefined) { headers["Content-Type"] = "application/json"; body = JSON.stringify(options.json); }
  else if (options.body !== undefined) { headers["Content-Type"] = options.type; body = options.body; }
  const response = await fetch(path, { method, headers, body });
  if (!response.ok) {
    let problem = {};
    try { problem = await response.json(); } catch (_) { problem = { detail: `${response.status} ${response.statusText}` }; }
    if (response.status === 401 && !options.key) { signOut("The server refused the key (revoked?): sign in again."); }
    throw new Problem(response.status, problem);
  }
  if (options.blob) return response; // the caller reads headers and body
  return response.status === 204 ? null : response.json();
}

/** Every row of a paginated list. */
async function all(path, member) {
  const rows = [];
  let cursor = null;
  do {
    const sep = path.includes("?") ? "&" : "?";
    const page = await api("GET", `${path}${sep}limit=500${cursor ? `&cursor=${encodeURIComponent(cursor)}` : ""}`);
    rows.push(...page[member]);
    cursor = page.next_cursor;
  } while (cursor);
  return rows;
}

// ---------------------------------------------------------------- forms

/** A labelled input whose errors the API names by `pointer`. */
function field(label, name, options = {}) {
  const id = `f-${name}`;
  const input = options.choices
    ? h("select", { id, name }, options.choices.map(([value, text]) => h("option", { value, selected: String(value) === String(options.value ?? "") }, text)))
    : h("input", {
        // Numbers are text read by `number`: a browser's number input reports a typo as empty.
        id, name, type: options.type || "text", value: options.value ?? "", required: options.required, placeholder: options.placeholder,
        autocomplete: options.autocomplete || "off", inputmode: options.type ? undefined : "decimal",
      });
  input.dataset.pointer = options.pointer || "";
  const hint = options.hint ? h("div", { class: "hint", id: `${id}-hint` }, options.hint) : null;
  const error = h("div", { class: "error", id: `${id}-error` });
  input.setAttribute("aria-describedby", [hint && hint.id, error.id].filter(Boolean).join(" "));
  return h("div", { class: "field" }, h("label", { for: id }, label), input, hint, error);
}

/** A number from a form (a decimal comma accepted), undefined when empty; anything else is refused at its field. */
function number(form, name) {
  const input = form.elements[name];
  const text = input.value.trim().replace(",", ".");
  if (text === "") {
    if (input.required) throw new Problem(422, { detail: "required", pointer: input.dataset.pointer });
    return undefined;
  }
  const value = Number(text);
  if (!/^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/.test(text) || !Number.isFinite(value)) {
    throw new Problem(422, { detail: `not a number: ${input.value.trim()}`, pointer: input.dataset.pointer });
  }
  return value;
}

/** Drops the members left undefined. */
function defined(object) {
  return Object.fromEntries(Object.entries(object).filter(([, v]) => v !== undefined));
}

function clearErrors(form) {
  form.querySelectorAll("[aria-invalid]").forEach((el) => el.removeAttribute("aria-invalid"));
  form.querySelectorAll(".error").forEach((el) => { el.textContent = ""; });
  const alert = form.querySelector(".alert");
  if (alert) alert.textContent = "";
}

/** Shows an API problem next to the field its pointer names, else above the buttons. */
function showProblem(form, problem, pointerOf = (p) => p) {
  const pointer = problem.pointer !== undefined ? pointerOf(problem.pointer) : undefined;
  const input = pointer !== undefined && [...form.querySelectorAll("[data-pointer]")].find((el) => el.dataset.pointer === pointer);
  if (input) {
    input.setAttribute("aria-invalid", "true");
    // The detail repeats the pointer ("/limits/cp_w: must be…"); beside the field it need not.
    const prefix = `${problem.pointer}: `;
    document.getElementById(`${input.id}-error`).textContent = problem.message.startsWith(prefix) ? problem.message.slice(prefix.length) : problem.message;
    input.focus();
  } else {
    const alert = form.querySelector(".alert");
    alert.textContent = problem.message;
    alert.focus();
  }
}

/** Runs `action` for a submitted form: button disabled, errors shown where they belong. */
function onSubmit(form, action, pointerOf) {
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(form);
    const buttons = form.querySelectorAll("button");
    buttons.forEach((b) => { b.disabled = true; });
    try {
      await action(event.submitter);
    } catch (error) {
      if (error instanceof Problem) showProblem(form, error, pointerOf);
      else form.querySelector(".alert").textContent = error.message;
    } finally {
      buttons.forEach((b) => { b.disabled = false; });
    }
  });
  return form;
}

function alertBox() { return h("div", { class: "alert", role: "alert", tabindex: "-1" }); }

function failure(error) {
  show(h("h1", {}, "Something went wrong"), h("p", { class: "alert", role: "alert" }, error.message));
}

// ---------------------------------------------------------------- sign in

/** Why the page last signed out by itself, shown on the sign-in page. */
let signedOutBecause = "";

function signOut(reason) {
  localStorage.removeItem(KEY_STORAGE);
  document.getElementById("nav").hidden = true;
  signedOutBecause = typeof reason === "string" ? reason : "";
  route();
}

function signIn() {
  document.getElementById("nav").hidden = true;
  const back = location.hash && location.hash !== "#/" ? location.hash : "#/plans";
  const form = h("form", { novalidate: true },
    signedOutBecause && h("p", { class: "alert", role: "alert" }, signedOutBecause),
    h("p", {}, "Sign in with an API key: `velopace serve` prints one (\u201capi key: vp_\u2026\u201d) when it starts on a new database; more are made with `velopace keys create` or through the API (POST /v1/keys)."),
    field("API key", "key", { type: "password", required: true, autocomplete: "current-password", pointer: "key" }),
    alertBox(),
    h("div", { class: "actions" }, h("button", { type: "submit" }, "Sign in")));
  onSubmit(form, async () => {
    const given = form.elements.key.value.trim();
    if (!given) throw new Problem(422, { detail: "give the API key", pointer: "key" });
    try {
      await api("GET", "/v1/keys", { key: given });
    } catch (error) {
      if (error instanceof Problem && error.status === 401) throw new Problem(401, { detail: "the server does not know this key", pointer: "key" });
      throw error;
    }
    localStorage.setItem(KEY_STORAGE, given);
    signedOutBecause = "";
    go(back);
  });
  show(h("h1", {}, "Sign in"), form);
}

// ---------------------------------------------------------------- riders

const RIDER_FIELDS = [
  ["Mass, rider + bike (kg)", "mass_kg", "/rider/mass_kg", { required: true, min: 10, max: 500 }],
  ["CdA (m²)", "cda_m2", "/rider/cda_m2", { required: true, hint: "drag area, e.g. 0.25 on a TT bike" }],
  ["Crr", "crr", "/rider/crr", { hint: "rolling resistance; default 0.004" }],
  ["Drivetrain efficiency", "drivetrain_efficiency", "/rider/drivetrain_efficiency", { hint: "default 0.976" }],
];
const RIDER_LIMITS = [
  ["CP (W)", "cp_w", "/limits/cp_w", { hint: "critical power; with W′, limits the plan's W′ balance" }],
  ["W′ (J)", "w_prime_j", "/limits/w_prime_j", { hint: "e.g. 20000" }],
  ["Default mean power (W)", "mean_power_w", "/limits/mean_power_w", {}],
  ["Default max power (W)", "max_power_w", "/limits/max_power_w", {}],
];

async function ridersView(id) {
  const riders = await all("/v1/riders", "riders");
  const editing = id ? await api("GET", `/v1/riders/${encodeURIComponent(id)}`) : null;
  const rows = riders.map((r) => h("tr", {},
    h("td", {}, h("a", { href: `#/riders/${r.id}` }, r.name)),
    h("td", { class: "num" }, r.rider.mass_kg), h("td", { class: "num" }, r.rider.cda_m2 ?? "table"),
    h("td", { class: "num" }, r.rider.crr ?? "0.004"),
    h("td", { class: "num" }, r.limits && r.limits.cp_w ? `${r.limits.cp_w} W / ${r.limits.w_prime_j ?? "–"} J` : "–")));
  const list = riders.length
    ? h("div", { class: "table-wrap" }, h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Rider"), h("th", { class: "num" }, "kg"), h("th", { class: "num" }, "CdA m²"), h("th", { class: "num" }, "Crr"), h("th", { class: "num" }, "CP / W′"))), h("tbody", {}, rows)))
    : h("p", { class: "muted" }, "No riders yet.");
  show(h("h1", {}, "Riders"), list, h("h2", { id: "rider-form-title" }, editing ? `Edit ${editing.name}` : "New rider"), riderForm(editing));
}

function riderForm(editing) {
  const doc = editing ? editing.rider : {};
  const limits = (editing && editing.limits) || {};
  const form = h("form", { novalidate: true, "aria-labelledby": "rider-form-title" },
    h("fieldset", {}, h("legend", {}, "Rider"), h("div", { class: "fields" },
      field("Name", "name", { type: "text", value: editing ? editing.name : "", required: true, pointer: "/name" }),
      RIDER_FIELDS.map(([label, name, pointer, o]) => field(label, name, { ...o, pointer, value: doc[name] })))),
    h("fieldset", {}, h("legend", {}, "Default limits for this rider's plans (optional)"), h("div", { class: "fields" },
      RIDER_LIMITS.map(([label, name, pointer, o]) => field(label, name, { ...o, pointer, value: limits[name] })))),
    alertBox(),
    h("div", { class: "actions" },
      h("button", { type: "submit" }, editing ? "Save rider" : "Create rider"),
      editing && h("button", { type: "button", class: "danger", onclick: () => guarded(form.querySelector(".alert"), async () => {
        if (!confirm(`Delete the rider ${editing.name}?`)) return;
        await api("DELETE", `/v1/riders/${encodeURIComponent(editing.id)}`);
        status(`Deleted ${editing.name}.`);
        go("#/riders");
      }) }, "Delete rider"),
      editing && h("a", { class: "button secondary", href: "#/riders" }, "New rider")));
  onSubmit(form, async () => {
    // Members the form does not show (yaw tables, wheels, lean) are kept as stored.
    const rider = { ...doc };
    for (const [, name] of RIDER_FIELDS) { const v = number(form, name); if (v === undefined) delete rider[name]; else rider[name] = v; }
    const kept = { ...limits };
    for (const [, name] of RIDER_LIMITS) { const v = number(form, name); if (v === undefined) delete kept[name]; else kept[name] = v; }
    const name = form.elements.name.value.trim();
    if (!name) throw new Problem(422, { detail: "required", pointer: "/name" });
    const body = defined({ name, rider, limits: Object.keys(kept).length ? kept : undefined });
    const saved = editing
      ? await api("PUT", `/v1/riders/${encodeURIComponent(editing.id)}`, { json: body })
      : await api("POST", "/v1/riders", { json: body });
    status(`Saved ${saved.name}.`);
    go(`#/riders/${saved.id}`);
  });
  return form;
}

// ---------------------------------------------------------------- courses

/** The content type the API reads a course file as, from its name. */
function courseType(fileName) {
  const name = fileName.toLowerCase().replace(/\.gz$/, "");
  if (name.endsWith(".gpx")) return "application/gpx+xml";
  if (name.endsWith(".tcx")) return "application/vnd.garmin.tcx+xml";
  if (name.endsWith(".fit")) return "application/vnd.ant.fit";
  if (name.endsWith(".json")) return "application/json";
  return null;
}

async function coursesView() {
  const courses = await all("/v1/courses", "courses");
  const rows = courses.map((c) => h("tr", {},
    h("td", {}, h("a", { href: `#/courses/${c.id}` }, c.name)),
    h("td", { class: "num" }, fmt.km(c.summary.distance_m)), h("td", { class: "num" }, Math.round(c.summary.ascent_m)),
    h("td", {}, c.source), h("td", {}, fmt.date(c.created_at))));
  show(h("h1", {}, "Courses"),
    h("div", { class: "table-wrap" }, h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Course"), h("th", { class: "num" }, "km"), h("th", { class: "num" }, "ascent m"), h("th", {}, "source"), h("th", {}, "added"))), h("tbody", {}, rows))),
    h("h2", { id: "upload-title" }, "Upload a course"), uploadForm());
}

function uploadForm() {
  let chosen = null;
  const fileInput = h("input", { id: "f-file", name: "file", type: "file", accept: ".gpx,.tcx,.fit,.json,.gz", "aria-describedby": "f-file-hint f-file-error" });
  fileInput.dataset.pointer = "file";
  const nameField = field("Name", "name", { type: "text", pointer: "name", hint: "default: the file's name" });
  let autoName = "";
  const choose = (file) => {
    chosen = file;
    const name = nameField.querySelector("input");
    // The file's name without its extensions, unless the coach typed a name of their own.
    if (!name.value || name.value === autoName) {
      autoName = file.name.replace(/\.gz$/i, "").replace(/\.[A-Za-z0-9]{1,5}$/, "");
      name.value = autoName;
    }
    drop.querySelector(".chosen").textContent = `${file.name} (${Math.round(file.size / 1024)} KB)`;
  };
  fileInput.addEventListener("change", () => { if (fileInput.files[0]) choose(fileInput.files[0]); });
  const drop = h("div", { class: "drop" },
    h("label", { for: "f-file" }, "Drop a GPX, TCX or FIT file here, or choose one: "), fileInput,
    h("div", { class: "hint", id: "f-file-hint" }, "GPS tracks are resampled every 10 m and their elevation smoothed over 50 m."),
    h("div", { class: "chosen muted", "aria-live": "polite" }),
    h("div", { class: "error", id: "f-file-error" }));
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over"); if (e.dataTransfer.files[0]) choose(e.dataTransfer.files[0]); });
  const form = h("form", { novalidate: true, "aria-labelledby": "upload-title" }, drop, h("div", { class: "fields" }, nameField), alertBox(),
    h("div", { class: "actions" }, h("button", { type: "submit" }, "Upload course")));
  onSubmit(form, async () => {
    if (!chosen) throw new Problem(422, { detail: "choose a course file", pointer: "file" });
    const type = courseType(chosen.name);
    if (!type) throw new Problem(422, { detail: "a course is a .gpx, .tcx, .fit or .json file (optionally .gz)", pointer: "file" });
    const name = form.elements.name.value.trim() || chosen.name;
    status("Uploading…", true);
    try {
      const saved = await api("POST", `/v1/courses?name=${encodeURIComponent(name)}`, { body: chosen, type });
      go(`#/courses/${saved.id}`);
    } finally {
      status("");
    }
  }, (pointer) => (pointer === "" || pointer.startsWith("/") ? "file" : pointer));
  return form;
}

async function courseView(id) {
  const course = await api("GET", `/v1/courses/${encodeURIComponent(id)}`);
  const p = course.profile;
  const rename = h("form", { novalidate: true, "aria-label": "Rename" }, h("div", { class: "fields" },
    field("Name", "name", { type: "text", value: course.name, pointer: "/name" })), alertBox(),
    h("div", { class: "actions" },
      h("button", { type: "submit" }, "Rename"),
      h("a", { class: "button secondary", href: `#/plans/new?course=${course.id}` }, "Plan on this course"),
      h("button", { type: "button", class: "danger", onclick: () => guarded(rename.querySelector(".alert"), async () => {
        if (!confirm(`Delete the course ${course.name}?`)) return;
        await api("DELETE", `/v1/courses/${encodeURIComponent(course.id)}`);
        status(`Deleted ${course.name}.`);
        go("#/courses");
      }) }, "Delete course")));
  onSubmit(rename, async () => {
    await api("PATCH", `/v1/courses/${encodeURIComponent(course.id)}`, { json: { name: rename.elements.name.value.trim() } });
    status("Renamed.");
    route();
  });
  const sum = course.summary;
  show(h("h1", {}, course.name),
    h("div", { class: "cards" }, card("Distance", `${fmt.km(sum.distance_m)} km`), card("Ascent", `${Math.round(sum.ascent_m)} m`),
      card("Steepest", `${(sum.max_grade * 100).toFixed(1)} %`), card("Sections", sum.sections)),
    chart([{ label: "Elevation", unit: "m", xs: p.distance_m, ys: p.elevation_m, color: "var(--elev)", fill: true }],
      `Elevation of ${course.name} against distance`),
    p.lat_deg ? routeMap(p, null, `The route of ${course.name}`) : h("p", { class: "muted" }, "This course has no positions, so there is no route to draw."),
    rename);
}

function card(label, value, id) {
  return h("div", { class: "card", id }, h("div", { class: "label" }, label), h("div", { class: "value" }, value));
}

// ---------------------------------------------------------------- charts

/** Ticks at a round step over [lo, hi]. */
function ticks(lo, hi, count) {
  const raw = (hi - lo) / Math.max(count, 1);
  const mag = 10 ** Math.floor(Math.log10(raw || 1));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((m) => m >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(+v.toFixed(10));
  return out;
}

/**
 * Panels stacked over one distance axis, each a series (or several)
 * `{label, unit, xs, ys, color, fill, step, extra: [{xs, ys, color, step, label}]}`.
 */
function chart(panels, caption) {
  // As wide as the page (within 360–900), so that its text stays legible on a phone.
  const width = Math.round(Math.min(900, Math.max(360, view().clientWidth - 40)));
  const left = 56, right = 12, panelHeight = width < 600 ? 100 : 120, gap = 26, top = 8;
  const xMax = Math.max(...panels.map((p) => p.xs[p.xs.length - 1]));
  const height = top + panels.length * (panelHeight + gap) + 18;
  const x = (m) => left + (m / xMax) * (width - left - right);
  const root = s("svg", { viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": caption });
  panels.forEach((panel, i) => {
    const y0 = top + i * (panelHeight + gap) + 14;
    const series = [{ xs: panel.xs, ys: panel.ys, color: panel.color, step: panel.step, stepEnd: panel.stepEnd, fill: panel.fill, width: panel.width }, ...(panel.extra || [])];
    const values = series.flatMap((p) => p.ys).filter(Number.isFinite);
    let lo = Math.min(...values), hi = Math.max(...values);
    if (panel.zero) lo = Math.min(lo, 0);
    if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
    const pad = (hi - lo) * 0.06; lo -= panel.zero && lo === 0 ? 0 : pad; hi += pad;
    const y = (v) => y0 + panelHeight - ((v - lo) / (hi - lo)) * panelHeight;
    const g = s("g", { class: `panel panel-${panel.key || i}`, "aria-label": panel.label });
    g.append(s("text", { x: left, y: y0 - 4, "font-size": 13, fill: "#1b1f24", "font-weight": 600 }, `${panel.label} (${panel.unit})`));
    for (const t of ticks(lo, hi, 3)) {
      g.append(s("line", { x1: left, x2: width - right, y1: y(t), y2: y(t), stroke: "#e3e7ec" }));
      g.append(s("text", { x: left - 6, y: y(t) + 4, "font-size": 11, "text-anchor": "end", fill: "#4f5965" }, t));
    }
    for (const line of series) {
      let d = "";
      line.xs.forEach((m, k) => {
        const px = x(m).toFixed(1), py = y(line.ys[k]).toFixed(1);
        if (k === 0) d += `M${px},${py}`;
        else if (line.step) d += `H${px}V${py}`;
        else if (line.stepEnd) d += `V${py}H${px}`;
        else d += `L${px},${py}`;
      });
      if (line.fill) {
        g.append(s("path", { d: `${d}V${y0 + panelHeight}H${x(line.xs[0]).toFixed(1)}Z`, fill: line.color, opacity: 0.25, stroke: "none" }));
      }
      g.append(s("path", { d, fill: "none", stroke: line.color, "stroke-width": line.width || 1.6, "stroke-dasharray": line.dash, class: line.className }));
    }
    panels.length && g.append(s("line", { x1: left, x2: width - right, y1: y0 + panelHeight, y2: y0 + panelHeight, stroke: "#8c96a3" }));
    root.append(g);
  });
  const axisY = top + panels.length * (panelHeight + gap);
  for (const t of ticks(0, xMax / 1000, 8)) {
    root.append(s("text", { x: x(t * 1000), y: axisY + 2, "font-size": 11, "text-anchor": "middle", fill: "#4f5965" }, t));
  }
  root.append(s("text", { x: width - right, y: axisY + 16, "font-size": 11, "text-anchor": "end", fill: "#4f5965" }, "km"));
  // A cursor that reads every panel at the pointer's distance.
  const cursor = s("line", { y1: top, y2: axisY - 12, stroke: "#1b1f24", "stroke-dasharray": "3 3", visibility: "hidden" });
  root.append(cursor);
  const readout = h("div", { class: "legend muted", "aria-hidden": "true" }, "\u00a0");
  root.addEventListener("pointermove", (e) => {
    const box = root.getBoundingClientRect();
    const px = ((e.clientX - box.left) / box.width) * width;
    const m = Math.min(Math.max(((px - left) / (width - left - right)) * xMax, 0), xMax);
    cursor.setAttribute("x1", x(m)); cursor.setAttribute("x2", x(m)); cursor.setAttribute("visibility", "visible");
    readout.textContent = `${fmt.km(m)} km · ` + panels.map((p) => `${p.label} ${interpAt(p, m)}`).join(" · ");
  });
  root.addEventListener("pointerleave", () => cursor.setAttribute("visibility", "hidden"));
  const legend = h("div", { class: "legend" }, panels.flatMap((p) => [p, ...(p.extra || [])]).filter((p) => p.legend).map((p) =>
    h("span", {}, swatch(p.color), p.legend)));
  return h("figure", { class: "chart", style: undefined }, root, readout, legend, h("figcaption", {}, caption));
}

function interpAt(panel, m) {
  const v = panel.step ? panel.ys[Math.max(0, panel.xs.findIndex((x) => x >= m))] : interp(panel.xs, panel.ys, m);
  return Number.isFinite(v) ? `${v.toFixed(panel.digits ?? 0)} ${panel.unit}` : "–";
}

function swatch(color) {
  const sw = h("span", { class: "swatch" });
  sw.style.background = color;
  return sw;
}

/** Blue (easy) to red (hard) over [lo, hi]. */
function powerColor(w, lo, hi) {
  const stops = [[33, 102, 172], [103, 169, 207], [253, 219, 121], [239, 138, 98], [178, 24, 43]];
  const f = hi > lo ? Math.min(Math.max((w - lo) / (hi - lo), 0), 1) : 0.5;
  const k = Math.min(Math.floor(f * (stops.length - 1)), stops.length - 2);
  const t = f * (stops.length - 1) - k;
  const c = stops[k].map((a, j) => Math.round(a + (stops[k + 1][j] - a) * t));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

/** The route as a polyline in its own frame (north up), coloured by the plan's power if given. */
function routeMap(profile, intervals, caption) {
  const lat0 = profile.lat_deg.reduce((a, b) => a + b, 0) / profile.lat_deg.length;
  const k = Math.cos((lat0 * Math.PI) / 180);
  const xs = profile.lon_deg.map((lon) => lon * k), ys = profile.lat_deg.map((lat) => -lat);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  // A frame of fixed proportions, the route centred in it at one scale for both axes.
  const w = Math.round(Math.min(900, Math.max(360, view().clientWidth - 40))), hgt = Math.round(w * 0.6), pad = 14;
  const scale = Math.min((w - 2 * pad) / Math.max(x1 - x0, 1e-12), (hgt - 2 * pad) / Math.max(y1 - y0, 1e-12));
  const ox = (w - (x1 - x0) * scale) / 2, oy = (hgt - (y1 - y0) * scale) / 2;
  const px = (i) => (ox + (xs[i] - x0) * scale).toFixed(1), py = (i) => (oy + (ys[i] - y0) * scale).toFixed(1);
  const root = s("svg", { viewBox: `0 0 ${w} ${hgt}`, role: "img", "aria-label": caption });
  let lo = 0, hi = 0;
  if (intervals) { lo = Math.min(...intervals.map((i) => i.power_w)); hi = Math.max(...intervals.map((i) => i.power_w)); }
  // One polyline per run of points in the same colour.
  let run = [0], color = null;
  const flush = () => { if (run.length > 1) root.append(s("polyline", { points: run.map((i) => `${px(i)},${py(i)}`).join(" "), fill: "none", stroke: color, "stroke-width": 3, "stroke-linejoin": "round", "stroke-linecap": "round", class: "route-line" })); };
  for (let i = 1; i < xs.length; i++) {
    const mid = (profile.distance_m[i - 1] + profile.distance_m[i]) / 2;
    const c = intervals ? powerColor(rowAt(intervals, mid).power_w, lo, hi) : "#0b4f9e";
    if (c !== color && run.length > 1) { flush(); run = [i - 1]; }
    color = c; run.push(i);
  }
  // A dark casing under the colours, so that every stretch shows on white.
  root.prepend(s("polyline", { points: xs.map((_, i) => `${px(i)},${py(i)}`).join(" "), fill: "none", stroke: "#1b1f24", "stroke-width": 5.5, "stroke-linejoin": "round", "stroke-linecap": "round" }));
  flush();
  const last = xs.length - 1;
  root.append(s("circle", { cx: px(0), cy: py(0), r: 6, fill: "#0a6b35" }, s("title", {}, "start")));
  root.append(s("circle", { cx: px(last), cy: py(last), r: 6, fill: "none", stroke: "#1b1f24", "stroke-width": 3 }, s("title", {}, "finish")));
  const legend = intervals
    ? h("div", { class: "legend" }, h("span", {}, swatch(powerColor(lo, lo, hi)), `${fmt.w(lo)} W`), h("span", {}, swatch(powerColor((lo + hi) / 2, lo, hi)), `${fmt.w((lo + hi) / 2)} W`), h("span", {}, swatch(powerColor(hi, lo, hi)), `${fmt.w(hi)} W`), h("span", { class: "muted" }, "● start  ○ finish"))
    : h("div", { class: "legend muted" }, "● start  ○ finish");
  return h("figure", { class: "route" }, root, legend, h("figcaption", {}, caption));
}

// ---------------------------------------------------------------- plans

async function names() {
  const [riders, courses] = await Promise.all([all("/v1/riders", "riders"), all("/v1/courses", "courses")]);
  return { riders, courses, rider: new Map(riders.map((r) => [r.id, r])), course: new Map(courses.map((c) => [c.id, c])) };
}

async function plansView() {
  const [plans, known] = await Promise.all([api("GET", "/v1/plans?limit=100"), names()]);
  const rows = plans.plans.map((p) => h("tr", {},
    h("td", {}, h("a", { href: `#/plans/${p.id}` }, fmt.date(p.created_at))),
    h("td", {}, p.course_id ? (known.course.get(p.course_id) || {}).name || "(deleted course)" : "(course given in the request)"),
    h("td", {}, p.rider_id ? (known.rider.get(p.rider_id) || {}).name || "(deleted rider)" : "(rider given in the request)"),
    h("td", {}, p.strategy || ""),
    h("td", { class: "num" }, p.predicted_time_s ? fmt.time(p.predicted_time_s) : ""),
    h("td", { class: "num" }, p.summary ? fmt.w(p.summary.mean_power_w) : "")));
  show(h("h1", {}, "Plans"),
    h("div", { class: "actions" }, h("a", { class: "button", href: "#/plans/new" }, "New plan")),
    plans.plans.length
      ? h("div", { class: "table-wrap" }, h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Made"), h("th", {}, "Course"), h("th", {}, "Rider"), h("th", {}, "Strategy"), h("th", { class: "num" }, "Time"), h("th", { class: "num" }, "Mean W"))), h("tbody", {}, rows)))
      : h("p", { class: "muted" }, known.riders.length ? "No plans yet." : "No plans yet. Start by adding a rider under Riders, then make a plan on one of your courses."));
}

const LIMIT_FIELDS = [
  ["Mean power at most (W)", "mean_power_w", { hint: "what the rider can hold over the whole ride" }],
  ["Max power (W)", "max_power_w", {}],
  ["Min power (W)", "min_power_w", {}],
  ["Best 30 s power at most (W)", "peak_30s_w", {}],
  ["Normalized power at most (W)", "normalized_power_w", {}],
  ["CP (W)", "cp_w", { hint: "with W′: the W′ balance stays ≥ 0" }],
  ["W′ (J)", "w_prime_j", {}],
];

/**
 * Maps a batch item's pointer onto the form's: the items differ only in
 * their mean power, which the batch field gives.
 */
const batchPointer = (pointer) =>
  /^\/items\/\d+\/limits\/mean_power_w$/.test(pointer) ? "batch_means" : pointer.replace(/^\/items\/\d+/, "");

async function planForm(query) {
  const known = await names();
  if (!known.riders.length || !known.courses.length) {
    show(h("h1", {}, "New plan"), h("p", {}, "A plan needs a rider and a course: ",
      !known.riders.length && h("a", { href: "#/riders" }, "add a rider"), !known.riders.length && !known.courses.length && " and ",
      !known.courses.length && h("a", { href: "#/courses" }, "upload a course"), "."));
    return;
  }
  const form = h("form", { novalidate: true, "aria-labelledby": "plan-title" },
    h("fieldset", {}, h("legend", {}, "Who and where"), h("div", { class: "fields" },
      field("Rider", "rider_id", { pointer: "/rider_id", choices: known.riders.map((r) => [r.id, r.name]) }),
      field("Course", "course_id", { pointer: "/course/course_id", value: query.get("course"), choices: known.courses.map((c) => [c.id, `${c.name} (${fmt.km(c.summary.distance_m)} km)`]) }),
      field("Strategy", "strategy", { pointer: "/options/strategy", choices: [["optimal", "optimal (fastest within the limits)"], ["steady_speed", "steady speed"], ["constant", "constant power"]] }))),
    h("fieldset", {}, h("legend", {}, "Weather"), h("div", { class: "fields" },
      field("Temperature (°C)", "temperature_c", { pointer: "/environment/temperature_c", value: 20 }),
      field("Wind speed (m/s)", "wind_speed_mps", { pointer: "/environment/wind_speed_mps", value: 0 }),
      field("Wind from (°)", "wind_from_deg", { pointer: "/environment/wind_from_deg", value: 0, hint: "where the wind blows from: 0 north, 90 east" }))),
    h("fieldset", {}, h("legend", {}, "Limits"), h("p", { class: "hint muted" }, "Leave empty what should not be limited; a rider's default limits fill in the rest."), h("div", { class: "fields" },
      LIMIT_FIELDS.map(([label, name, o]) => field(label, name, { ...o, pointer: `/limits/${name}` })))),
    h("fieldset", {}, h("legend", {}, "Cues"), h("div", { class: "fields" },
      field("Cue interval (m)", "cue_interval_m", { pointer: "/options/cue_interval_m", value: 80 }),
      field("Compare mean powers (W)", "batch_means", { type: "text", pointer: "batch_means", placeholder: "e.g. 230, 240, 250", hint: "to plan several mean powers as one batch" }),
      h("div", { class: "field check" }, h("input", { id: "f-sensitivity", name: "sensitivity", type: "checkbox" }),
        h("label", { for: "f-sensitivity" }, "Show what moves the time (CdA, mass, Crr, wind, power)")))),
    alertBox(),
    h("div", { class: "actions" },
      h("button", { type: "submit", value: "plan" }, "Make plan"),
      h("button", { type: "submit", value: "batch", class: "secondary" }, "Make a batch of mean powers")));
  // The chosen rider's default limits show as placeholders and apply when
  // left empty; a rider without a default mean gets 250 W to start from.
  let suggested = "";
  const fillDefaults = () => {
    const defaults = (known.rider.get(form.elements.rider_id.value) || {}).limits || {};
    for (const [, name] of LIMIT_FIELDS) {
      form.elements[name].placeholder = defaults[name] !== undefined ? `${defaults[name]} (rider's default)` : "";
    }
    const mean = form.elements.mean_power_w;
    if (mean.value === suggested) {
      suggested = defaults.mean_power_w === undefined ? "250" : "";
      mean.value = suggested;
    }
  };
  form.elements.rider_id.addEventListener("change", fillDefaults);
  fillDefaults();
  // Enter in the batch field makes the batch, not a single plan.
  form.elements.batch_means.addEventListener("keydown", (e) => {
    if (e.key === "Enter") { e.preventDefault(); form.requestSubmit(form.querySelector("button[value=batch]")); }
  });
  const request = (mean) => ({
    rider_id: form.elements.rider_id.value,
    course: { course_id: form.elements.course_id.value },
    environment: defined({ temperature_c: number(form, "temperature_c"), wind_speed_mps: number(form, "wind_speed_mps"), wind_from_deg: number(form, "wind_from_deg") }),
    limits: defined({ ...Object.fromEntries(LIMIT_FIELDS.map(([, name]) => [name, number(form, name)])), ...(mean !== undefined ? { mean_power_w: mean } : {}) }),
    options: defined({ strategy: form.elements.strategy.value, cue_interval_m: number(form, "cue_interval_m"), sensitivity: form.elements.sensitivity.checked || undefined }),
  });
  onSubmit(form, async (button) => {
    if (button && button.value === "batch") {
      const means = form.elements.batch_means.value.split(/[,;\s]+/).filter(Boolean).map(Number);
      if (!means.length || means.some((m) => !Number.isFinite(m))) throw new Problem(422, { detail: "give mean powers in watts, separated by commas", pointer: "batch_means" });
      const batch = await api("POST", "/v1/batches", { json: { items: means.map((m) => request(m)) } });
      go(`#/batches/${batch.id}`);
      return;
    }
    const body = request();
    status("Planning…", true);
    try {
      // The answer is the plan document itself; where it is stored is in Location.
      const made = await api("POST", "/v1/plans", { json: body, blob: true });
      go(`#/plans/${made.headers.get("Location").split("/").pop()}`);
    } finally {
      status("");
    }
  }, batchPointer);
  show(h("h1", { id: "plan-title" }, "New plan"), form);
}

const EXPORTS = [
  ["fit-workout", "FIT workout (Garmin)"], ["fit-course", "FIT course (head unit)"], ["tcx-course", "TCX course"], ["gpx", "GPX route"],
  ["zwo", "Zwift ZWO"], ["erg", "ERG (watts)"], ["mrc", "MRC (% FTP)"], ["csv", "Intervals CSV"],
];
const NEEDS_ROUTE = new Set(["fit-course", "tcx-course", "gpx"]);
const NEEDS_FTP = new Set(["zwo", "mrc"]);

/** Fetches an export and saves it under the name the server gives. */
async function download(planId, format, ftp, form) {
  clearErrors(form);
  status("");
  try {
    const query = new URLSearchParams({ format });
    if (NEEDS_FTP.has(format) && ftp.trim()) query.set("ftp_w", ftp.trim());
    const response = await api("GET", `/v1/plans/${encodeURIComponent(planId)}/export?${query}`, { blob: true });
    const disposition = response.headers.get("content-disposition") || "";
    let name = (disposition.match(/filename="?([^";]+)"?/) || [])[1] || `plan-${planId}.${format}`;
    // Both FIT files are plan-{id}.fit from the API; saved side by side they need names of their own.
    if (format.startsWith("fit-")) name = name.replace(/\.fit$/, `-${format.slice(4)}.fit`);
    const url = URL.createObjectURL(await response.blob());
    const link = h("a", { href: url, download: name });
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
    status(`Downloaded ${name}.`);
  } catch (error) {
    if (error instanceof Problem) showProblem(form, error, (p) => (p === "ftp_w" ? "ftp_w" : p));
    else form.querySelector(".alert").textContent = error.message;
  }
}

async function planView(id) {
  const plan = await api("GET", `/v1/plans/${encodeURIComponent(id)}`);
  const [course, rider] = await Promise.all([
    plan.course_id ? api("GET", `/v1/courses/${encodeURIComponent(plan.course_id)}`).catch(() => null) : null,
    plan.rider_id ? api("GET", `/v1/riders/${encodeURIComponent(plan.rider_id)}`).catch(() => null) : null,
  ]);
  const title = `${course ? course.name : "Plan"}${rider ? ` · ${rider.name}` : ""}`;
  const sum = plan.summary;
  const faster = plan.baselines.reduce((best, b) => Math.min(best, b.predicted_time_s), Infinity);
  const hasRoute = course && course.profile && course.profile.lat_deg;
  const ftp = field("FTP for ZWO and MRC (W)", "ftp_w", { pointer: "ftp_w", hint: "the rider's FTP; workouts in % of FTP need it" });
  const downloads = h("form", { novalidate: true, "aria-label": "Downloads", onsubmit: (e) => e.preventDefault() },
    h("div", { class: "fields" }, ftp), alertBox(),
    h("div", { class: "actions" }, EXPORTS.filter(([f]) => hasRoute || !NEEDS_ROUTE.has(f)).map(([format, label]) =>
      h("button", { type: "button", class: "secondary", "data-format": format, onclick: () => download(plan.id, format, downloads.elements.ftp_w.value, downloads) }, label))));
  const panels = plan.profile ? planPanels(plan) : [];
  const actionsAlert = alertBox();
  show(
    h("h1", {}, title),
    h("p", { class: "muted" }, `${plan.strategy} plan made ${fmt.date(plan.created_at)}`),
    plan.warnings && plan.warnings.length ? h("div", { class: "warning", role: "note" }, plan.warnings.map((w) => h("p", {}, w))) : null,
    h("div", { class: "cards" },
      card("Predicted time", fmt.time(plan.predicted_time_s), "predicted-time"),
      card("Saves vs the best baseline", Number.isFinite(faster) ? `${(faster - plan.predicted_time_s).toFixed(1)} s` : "–", "time-saved"),
      card("Mean power", `${fmt.w(sum.mean_power_w)} W`), card("Normalized power", `${fmt.w(sum.normalized_power_w)} W`),
      card("Mean speed", `${fmt.kmh(sum.mean_speed_mps)} km/h`), card("Distance", `${fmt.km(sum.distance_m)} km`)),
    h("div", { class: "actions" },
      h("a", { class: "button", href: `#/plans/${plan.id}/ride` }, "Ride mode"),
      h("button", { type: "button", class: "danger", onclick: () => guarded(actionsAlert, async () => {
        if (!confirm("Delete this plan?")) return;
        await api("DELETE", `/v1/plans/${encodeURIComponent(plan.id)}`);
        status("Deleted the plan.");
        go("#/plans");
      }) }, "Delete plan")),
    actionsAlert,
    panels.length ? chart(panels, "Elevation, power (the cue targets as steps) and speed against distance") : h("p", { class: "muted" }, "This plan was made without its profile."),
    hasRoute ? routeMap(course.profile, plan.intervals, "The route, coloured by the plan's power") : null,
    h("div", { class: "two" },
      h("section", { "aria-labelledby": "baselines-title" }, h("h2", { id: "baselines-title" }, "Against the baselines"),
        h("table", { id: "baselines" }, h("thead", {}, h("tr", {}, h("th", {}, "Strategy"), h("th", { class: "num" }, "Time"), h("th", { class: "num" }, "This plan saves"))),
          h("tbody", {}, h("tr", {}, h("td", {}, `${plan.strategy} (this plan)`), h("td", { class: "num" }, fmt.time(plan.predicted_time_s)), h("td", { class: "num" }, "–")),
            plan.baselines.map((b) => h("tr", {}, h("td", {}, b.strategy), h("td", { class: "num" }, fmt.time(b.predicted_time_s)),
              h("td", { class: "num" }, `${b.time_saved_s.toFixed(1)} s (${b.time_saved_pct.toFixed(2)} %)`)))))),
      h("section", { "aria-labelledby": "limits-title" }, h("h2", { id: "limits-title" }, "Limits"),
        h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Limit"), h("th", { class: "num" }, "Value"), h("th", { class: "num" }, "Plan"), h("th", {}, "Kept"))),
          h("tbody", {}, plan.limits.map((l) => h("tr", {}, h("td", {}, LIMIT_NAMES[l.limit] || l.limit), h("td", { class: "num" }, l.value.toFixed(0)), h("td", { class: "num" }, l.actual.toFixed(1)), h("td", {}, l.satisfied ? "yes" : "NO"))))),
        plan.solver ? h("p", { class: "muted" }, `Solver: ${plan.solver.termination}, ${plan.solver.iterations} iterations, KKT residual ${plan.solver.kkt_residual.toExponential(1)}.`) : null)),
    plan.sensitivity ? sensitivityTable(plan.sensitivity) : null,
    h("h2", {}, "Downloads"), downloads,
    h("h2", { id: "cues-title" }, `Cues (${plan.cues.length})`),
    h("div", { class: "table-wrap" }, h("table", { id: "cues", "aria-labelledby": "cues-title" },
      h("thead", {}, h("tr", {}, h("th", { class: "num wide" }, "#"), h("th", { class: "num" }, "From km"), h("th", { class: "num wide" }, "Spoken at m"), h("th", { class: "num" }, "Target W"), h("th", { class: "num" }, "At"), h("th", {}, "Cue"))),
      h("tbody", {}, plan.cues.map((c, i) => h("tr", {}, h("td", { class: "num wide" }, i + 1), h("td", { class: "num" }, fmt.km(c.start_m)), h("td", { class: "num wide" }, Math.round(c.announce_at_m)),
        h("td", { class: "num" }, c.target_w), h("td", { class: "num" }, fmt.time(c.expected_elapsed_s)), h("td", {}, c.text)))))));
}

/** The sensitivity's parameters as a coach reads them: label, unit of a change. */
const SENSITIVITY_NAMES = {
  cda_m2: ["CdA (m²)", "%"], mass_kg: ["Mass (kg)", "%"], crr: ["Crr", "%"], wind_speed_mps: ["Wind speed (m/s)", "%"],
  wind_from_deg: ["Wind direction (° from)", "°"], power_w: ["Power (W, the plan's mean)", "%"],
};

/** How the plan's time moves with each parameter, its powers held. */
function sensitivityTable(sensitivity) {
  const signed = (x, digits) => `${x > 0 ? "+" : x < 0 ? "−" : ""}${Math.abs(x).toFixed(digits)}`;
  return h("section", { "aria-labelledby": "sensitivity-title" },
    h("h2", { id: "sensitivity-title" }, "What moves the time"),
    h("p", { class: "muted" }, "The plan's powers held: the change in time for a 1 % rise of each (1° for the wind's direction), and ridden again at larger changes."),
    h("div", { class: "table-wrap" }, h("table", { id: "sensitivity" },
      h("thead", {}, h("tr", {}, h("th", {}, "Parameter"), h("th", { class: "num" }, "In the plan"), h("th", { class: "num" }, "+1 % (+1°)"), h("th", {}, "Ridden again"))),
      h("tbody", {}, sensitivity.parameters.map((p) => {
        const [label, unit] = SENSITIVITY_NAMES[p.parameter] || [p.parameter, "%"];
        return h("tr", { "data-parameter": p.parameter },
          h("td", {}, label),
          h("td", { class: "num" }, p.base === null ? "–" : String(Number(p.base.toPrecision(4)))),
          h("td", { class: "num per-percent" }, `${signed(p.per_percent_s, 2)} s`),
          h("td", {}, p.changes.map((c) => `${signed(c.change, 0)} ${unit}: ${c.delta_s === null ? "stalls" : `${signed(c.delta_s, 1)} s`}`).join(" · ")));
      })))));
}

/** The plan's limits as a coach reads them, with the way each binds. */
const LIMIT_NAMES = {
  mean_power_w: "Mean power ≤ (W)", work_j: "Work ≤ (J)", normalized_power_w: "Normalized power ≤ (W)", max_power_w: "Power ≤ (W)",
  min_power_w: "Power ≥ (W)", peak_30s_w: "Best 30 s ≤ (W)", w_prime_balance_j: "W′ balance ≥ (J)", max_step_w: "Change between intervals ≤ (W)",
};

/** The plan's chart: elevation, power with the cue steps, speed and, with CP/W′, the W′ balance. */
function planPanels(plan) {
  const p = plan.profile;
  const cueXs = [], cueYs = [];
  plan.cues.forEach((c) => { cueXs.push(c.start_m); cueYs.push(c.target_w); });
  if (plan.cues.length) { cueXs.push(plan.cues[plan.cues.length - 1].end_m); cueYs.push(plan.cues[plan.cues.length - 1].target_w); }
  // The profile's power is that of the step ending at each row: drawn as steps from the previous row.
  const panels = [
    { key: "elevation", label: "Elevation", unit: "m", xs: p.distance_m, ys: p.elevation_m, color: "var(--elev)", fill: true, legend: "elevation" },
    { key: "power", label: "Power", unit: "W", xs: p.distance_m, ys: p.power_w, color: "var(--power)", stepEnd: true, width: 2.4, zero: true, legend: "power ridden",
      extra: [{ xs: cueXs, ys: cueYs, color: "#1b1f24", step: true, width: 1.4, dash: "5 3", className: "cue-steps", legend: "cue targets (rounded)", label: "Cue" }] },
    { key: "speed", label: "Speed", unit: "km/h", xs: p.distance_m, ys: p.speed_mps.map((v) => v * 3.6), color: "var(--speed)", digits: 1 },
  ];
  if (p.w_prime_balance_j) panels.push({ key: "wbal", label: "W′ balance", unit: "kJ", xs: p.distance_m, ys: p.w_prime_balance_j.map((j) => j / 1000), color: "var(--wbal)", zero: true, digits: 1 });
  return panels;
}

// ---------------------------------------------------------------- ride mode

/** What ride mode spoke, for the rider's screen and for tests. */
window.velopaceSpoken = [];

async function rideView(id) {
  const plan = await api("GET", `/v1/plans/${encodeURIComponent(id)}`);
  if (!plan.profile) { show(h("h1", {}, "Ride mode"), h("p", {}, "This plan was made without its profile, so it cannot be ridden here.")); return; }
  const course = plan.course_id ? await api("GET", `/v1/courses/${encodeURIComponent(plan.course_id)}`).catch(() => null) : null;
  const route = course && course.profile && course.profile.lat_deg ? course.profile : null;
  const ride = new Ride(plan, route);
  const target = h("div", { class: "target", id: "ride-target", "aria-live": "off" }, "–");
  const cueText = h("div", { class: "cue", id: "ride-cue" }, "Press start.");
  const next = h("div", { class: "next", id: "ride-next" }, "");
  const distance = card("Distance", "0.00 km", "ride-distance"), elapsed = card("Time", "0:00", "ride-elapsed"), delta = card("Against the plan", "±0:00", "ride-delta");
  const log = h("ol", { id: "spoken", "aria-live": "polite", "aria-label": "Cues spoken" });
  const speed = field("Simulation speed", "sim_speed", { choices: [[1, "real time"], [5, "5×"], [20, "20×"], [60, "60×"]], value: 1 });
  const pace = field("Simulated pace (% of plan speed)", "sim_pace", { value: 100, min: 50, max: 150 });
  const speak = h("input", { type: "checkbox", id: "f-speak", checked: true });
  const buttons = {
    sim: h("button", { type: "button", id: "ride-simulate" }, "Start simulated ride"),
    gps: h("button", { type: "button", id: "ride-gps", class: "secondary", disabled: !route || !navigator.geolocation }, "Start with GPS"),
    stop: h("button", { type: "button", id: "ride-stop", class: "secondary", disabled: true }, "Stop"),
  };
  const message = h("div", { class: "alert", role: "alert" });
  ride.onUpdate = (state) => {
    const cue = plan.cues[state.cue];
    target.textContent = `${cue.target_w} W`;
    target.dataset.cue = state.cue;
    cueText.textContent = cue.text;
    const upcoming = plan.cues[state.cue + 1];
    next.textContent = upcoming ? `Next: ${upcoming.target_w} W in ${Math.max(0, Math.round(upcoming.start_m - state.distance_m))} m` : `Finish in ${Math.max(0, Math.round(plan.summary.distance_m - state.distance_m))} m`;
    distance.querySelector(".value").textContent = `${fmt.km(state.distance_m)} km`;
    elapsed.querySelector(".value").textContent = fmt.time(state.elapsed_s);
    const d = delta.querySelector(".value");
    d.textContent = fmt.signed(state.behind_s);
    d.className = `value ${state.behind_s > 0.5 ? "behind" : state.behind_s < -0.5 ? "ahead" : ""}`;
  };
  ride.onSpeak = (entry) => {
    window.velopaceSpoken.push(entry);
    log.append(h("li", { "data-cue": entry.cue, "data-announce-m": entry.announce_at_m, "data-spoken-m": entry.spoken_at_m.toFixed(1) }, `${fmt.km(entry.spoken_at_m)} km: ${entry.text}`));
    log.scrollTop = log.scrollHeight;
    if (speak.checked && window.speechSynthesis) {
      const utterance = new SpeechSynthesisUtterance(entry.text);
      utterance.lang = "en";
      window.speechSynthesis.speak(utterance);
    }
  };
  ride.onEnd = (why) => { setRunning(false); cueText.textContent = why; };
  ride.onError = (why) => { message.textContent = why; };
  const setRunning = (running) => { buttons.sim.disabled = running; buttons.gps.disabled = running || !route || !navigator.geolocation; buttons.stop.disabled = !running; };
  buttons.sim.addEventListener("click", () => {
    message.textContent = "";
    window.velopaceSpoken = [];
    log.replaceChildren();
    setRunning(true);
    ride.simulate(Number(speed.querySelector("select").value), Number(pace.querySelector("input").value) / 100 || 1);
  });
  buttons.gps.addEventListener("click", () => {
    message.textContent = "";
    window.velopaceSpoken = [];
    log.replaceChildren();
    setRunning(true);
    ride.gps();
  });
  buttons.stop.addEventListener("click", () => { ride.stop(); setRunning(false); cueText.textContent = "Stopped."; });
  addEventListener("hashchange", () => ride.stop(), { once: true });
  show(
    h("h1", {}, `Ride: ${course ? course.name : "plan"}`),
    h("p", {}, h("a", { href: `#/plans/${plan.id}` }, "Back to the plan")),
    h("section", { class: "ride", "aria-label": "Current cue" }, target, cueText, next,
      h("div", { class: "cards" }, distance, elapsed, delta)),
    message,
    h("div", { class: "actions" }, buttons.sim, buttons.gps, buttons.stop, h("label", {}, speak, " speak the cues")),
    h("div", { class: "fields" }, speed, pace),
    h("p", { class: "muted" }, route ? "With GPS the position is snapped to the route; keep the screen on." : "This course has no positions: ride mode can only simulate it."),
    h("h2", {}, "Spoken"), log);
}

/** A ride along a plan: where the rider is, which cue holds, what to say. */
class Ride {
  constructor(plan, route) {
    this.plan = plan;
    this.route = route;
    this.timer = null;
    this.watch = null;
  }

  reset() {
    this.spoken = 0;
    this.distance_m = 0;
    this.routeIndex = 0;
  }

  /** Moves the rider to `distance_m` at `elapsed_s`: speaks each cue passed, updates the screen. */
  at(distance_m, elapsed_s) {
    const p = this.plan.profile;
    this.distance_m = Math.max(this.distance_m, Math.min(distance_m, this.plan.summary.distance_m));
    const cues = this.plan.cues;
    while (this.spoken < cues.length && cues[this.spoken].announce_at_m <= this.distance_m + 1e-9) {
      const cue = cues[this.spoken];
      this.onSpeak({ cue: this.spoken, announce_at_m: cue.announce_at_m, spoken_at_m: this.distance_m, text: cue.text });
      this.spoken += 1;
    }
    const cue = cues.indexOf(rowAt(cues, this.distance_m));
    const planned = interp(p.distance_m, p.elapsed_s, this.distance_m);
    this.onUpdate({ cue, distance_m: this.distance_m, elapsed_s, behind_s: elapsed_s - planned });
    if (this.distance_m >= this.plan.summary.distance_m - 0.5) { this.stop(); this.onEnd(`Finished in ${fmt.time(elapsed_s)}.`); }
  }

  /** Rides the plan's own speeds, `factor` times faster than real time, at `pace` of the plan's speed. */
  simulate(factor, pace) {
    this.stop();
    this.reset();
    const p = this.plan.profile;
    const started = performance.now();
    // At the line the clock stops at the simulated rider's own finish time.
    const finish_s = p.elapsed_s[p.elapsed_s.length - 1] / pace;
    const tick = () => {
      const elapsed_s = Math.min(((performance.now() - started) / 1000) * factor, finish_s);
      this.at(interp(p.elapsed_s, p.distance_m, elapsed_s * pace), elapsed_s);
    };
    tick();
    this.timer = setInterval(tick, 50);
  }

  /** Follows the device's position, snapped to the route. */
  gps() {
    this.stop();
    this.reset();
    let started = null;
    this.watch = navigator.geolocation.watchPosition((position) => {
      if (started === null) started = position.timestamp;
      const m = this.snap(position.coords.latitude, position.coords.longitude);
      this.at(m, (position.timestamp - started) / 1000);
    }, (error) => this.onError(`GPS: ${error.message}`), { enableHighAccuracy: true, maximumAge: 1000 });
  }

  /**
   * The distance along the route nearest the position, searched a little
   * behind and ahead of the last one (an out-and-back passes each place twice).
   */
  snap(lat, lon) {
    const r = this.route;
    const k = Math.cos((lat * Math.PI) / 180) * 111195, m = 111195;
    const from = Math.max(0, this.routeIndex - 20), to = Math.min(r.lat_deg.length - 1, this.routeIndex === 0 ? r.lat_deg.length - 1 : this.routeIndex + 300);
    let best = { d2: Infinity, at: this.distance_m, index: this.routeIndex };
    for (let i = from; i < to; i++) {
      const ax = (r.lon_deg[i] - lon) * k, ay = (r.lat_deg[i] - lat) * m;
      const bx = (r.lon_deg[i + 1] - lon) * k, by = (r.lat_deg[i + 1] - lat) * m;
      const dx = bx - ax, dy = by - ay, len2 = dx * dx + dy * dy;
      const t = len2 > 0 ? Math.min(Math.max(-(ax * dx + ay * dy) / len2, 0), 1) : 0;
      const cx = ax + t * dx, cy = ay + t * dy, d2 = cx * cx + cy * cy;
      if (d2 < best.d2) best = { d2, at: r.distance_m[i] + t * (r.distance_m[i + 1] - r.distance_m[i]), index: i };
    }
    this.routeIndex = best.index;
    return best.at;
  }

  stop() {
    if (this.timer !== null) { clearInterval(this.timer); this.timer = null; }
    if (this.watch !== null) { navigator.geolocation.clearWatch(this.watch); this.watch = null; }
  }
}

// ---------------------------------------------------------------- batches

async function batchesView() {
  const batches = await all("/v1/batches", "batches");
  show(h("h1", {}, "Batches"),
    batches.length
      ? h("div", { class: "table-wrap" }, h("table", {}, h("thead", {}, h("tr", {}, h("th", {}, "Made"), h("th", {}, "Status"), h("th", { class: "num" }, "Done"), h("th", { class: "num" }, "Failed"), h("th", { class: "num" }, "Items"))),
        h("tbody", {}, batches.map((b) => h("tr", {}, h("td", {}, h("a", { href: `#/batches/${b.id}` }, fmt.date(b.created_at))), h("td", {}, b.status),
          h("td", { class: "num" }, b.done), h("td", { class: "num" }, b.failed), h("td", { class: "num" }, b.total))))))
      : h("p", { class: "muted" }, "No batches yet: the plan form makes one for several mean powers."));
}

async function batchView(id) {
  const here = location.hash;
  // Drawn once; each refresh updates the progress, the rows and the button
  // in place, so that focus and the screen reader's place are kept.
  const label = h("p", { "aria-live": "polite" }, h("label", { for: "batch-progress", id: "batch-label" }));
  const bar = h("progress", { id: "batch-progress", max: 1, value: 0 });
  const alert = alertBox();
  const cancel = h("button", { type: "button", class: "danger", onclick: () => guarded(alert, async () => {
    await api("POST", `/v1/batches/${encodeURIComponent(id)}/cancel`);
    await refresh();
  }) }, "Cancel the pending items");
  const body = h("tbody");
  const plans = new Map();
  show(h("h1", {}, "Batch"), label, bar, alert, h("div", { class: "actions" }, cancel),
    h("div", { class: "table-wrap" }, h("table", { id: "batch-items" },
      h("thead", {}, h("tr", {}, h("th", { class: "num" }, "Item"), h("th", {}, "Status"), h("th", { class: "num" }, "Mean W"),
        h("th", { class: "num" }, "Time"), h("th", { class: "num" }, "vs fastest"), h("th", {}, "Plan or problem"))), body)));
  const refresh = async () => {
    const b = await api("GET", `/v1/batches/${encodeURIComponent(id)}`);
    if (location.hash !== here) return;
    // The items' plans as the plan list shows them (mean power, time), newest first.
    const wanted = b.items.filter((i) => i.plan_id && !plans.has(i.plan_id)).length;
    if (wanted) {
      const listed = await api("GET", "/v1/plans?limit=500");
      for (const p of listed.plans) plans.set(p.id, p);
    }
    const finished = b.done + b.failed + b.cancelled;
    label.firstChild.textContent = `${finished} of ${b.total} items finished (${b.done} planned, ${b.failed} failed, ${b.cancelled} cancelled) — ${b.status}`;
    bar.max = b.total;
    bar.value = finished;
    cancel.hidden = b.status !== "running";
    const times = b.items.map((i) => plans.get(i.plan_id)).filter(Boolean).map((p) => p.predicted_time_s);
    const fastest = Math.min(...times);
    body.replaceChildren(...b.items.map((item) => {
      const p = plans.get(item.plan_id);
      return h("tr", {}, h("td", { class: "num" }, item.position + 1), h("td", {}, item.status),
        h("td", { class: "num" }, p && p.summary ? fmt.w(p.summary.mean_power_w) : ""),
        h("td", { class: "num" }, p ? fmt.time(p.predicted_time_s) : ""),
        h("td", { class: "num" }, p ? `+${(p.predicted_time_s - fastest).toFixed(1)} s` : ""),
        h("td", {}, item.plan_id ? h("a", { href: `#/plans/${item.plan_id}` }, p && p.summary ? `the ${fmt.w(p.summary.mean_power_w)} W plan` : "the plan")
          : item.error ? (item.error.detail || item.error.title) : ""));
    }));
    if (b.status === "running") setTimeout(() => { if (location.hash === here) refresh().catch((e) => { alert.textContent = e.message; }); }, 1000);
  };
  await refresh();
}

// ---------------------------------------------------------------- routing

const ROUTES = [
  [/^#\/plans\/new$/, (m, q) => planForm(q)],
  [/^#\/plans\/([^/]+)\/ride$/, (m) => rideView(m[1])],
  [/^#\/plans\/([^/]+)$/, (m) => planView(m[1])],
  [/^#\/riders\/([^/]+)$/, (m) => ridersView(m[1])],
  [/^#\/riders$/, () => ridersView()],
  [/^#\/courses\/([^/]+)$/, (m) => courseView(m[1])],
  [/^#\/courses$/, () => coursesView()],
  [/^#\/batches\/([^/]+)$/, (m) => batchView(m[1])],
  [/^#\/batches$/, () => batchesView()],
  [/^(#\/?(plans)?)?$/, () => plansView()],
];

let lastRoute = null;

async function route() {
  if (!key()) { signIn(); return; }
  document.getElementById("nav").hidden = false;
  const [path, search] = location.hash.split("?");
  const query = new URLSearchParams(search || "");
  for (const link of document.querySelectorAll("#nav a")) {
    const current = link.getAttribute("href") === path || (path.startsWith(link.getAttribute("href") + "/") && !(link.getAttribute("href") === "#/plans" && path === "#/plans/new"));
    if (current) link.setAttribute("aria-current", "page"); else link.removeAttribute("aria-current");
  }
  const found = ROUTES.find(([pattern]) => pattern.test(path));
  if (!found) { show(h("h1", {}, "Not found"), h("p", {}, h("a", { href: "#/plans" }, "Back to the plans"))); return; }
  if (location.hash !== lastRoute) scrollTo(0, 0);
  lastRoute = location.hash;
  // A message already showing ("Saved …") stays; "Loading…" goes once the page is drawn.
  const statusBox = document.getElementById("status");
  if (!statusBox.textContent) status("Loading…", true);
  try {
    await found[1](path.match(found[0]), query);
  } catch (error) {
    failure(error);
  } finally {
    if (statusBox.textContent === "Loading…") status("");
  }
}

addEventListener("hashchange", route);
addEventListener("DOMContentLoaded", () => {
  document.getElementById("sign-out").addEventListener("click", signOut);
  route();
});
