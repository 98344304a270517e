"""Number boxes that commit on Enter or blur, not per keystroke (:data:`SCRIPT`).

viser's number inputs, and the box beside every slider, send the server a value on every
keystroke (typing 100000 applies 1, 10, 100, 1000 and 10000 on the way) and drop an "e",
so ``1e5`` cannot be typed. :func:`install` adds one HTML element to the panel that runs
:data:`SCRIPT` in the page: it keeps the typing in the box and hands viser one value on
Enter or when the box loses focus (see the script's header). It also widens the box beside
each slider so six digits show. (The script is a string here, not a ``.js`` file, so an
installed wheel carries it without package data.)

viser renders HTML elements with ``innerHTML``, which does not run ``<script>`` tags; the
script runs from the ``onerror`` handler of an image whose source is an empty data URL
(it never loads, so the handler runs once, without a network request or a console error).
"""

from __future__ import annotations

import html

#: The page script (plain JavaScript, run once per tab).
SCRIPT = r"""
// Number boxes of the panel commit on Enter or when they lose focus, never per keystroke.
//
// viser's number inputs (Mantine NumberInput, also the box beside every slider) send a
// value to the server on every keystroke: typing 100000 applies 1, 10, 100, ... on the
// way, and the box drops an "e", so 1e5 cannot be typed. This script (installed once per
// page by app/server/number_entry.py) listens in the capture phase on the window, before
// React's own listeners on the page root, and keeps the typing to itself:
//
// - "input", "change" and key events of a number box do not reach React (the text is edited
//   natively: partial values are never sent, "1e5" and "-" can be typed);
// - Enter, or leaving the box, parses the text (scientific notation, a Unicode minus,
//   spaces and "_" as digit separators) and hands React the plain decimal digits in one
//   "input" event, which viser sends to the server as one value; the server applies or
//   refuses it (a refusal puts the previous value back and says why);
// - text that is not a number puts the previous value back and says so beside the box;
// - Escape puts the previous value back; ArrowUp / ArrowDown keep stepping as before.
(function () {
  if (window.__psmcNumberEntry) return;
  const PASS = "__psmcCommit";
  // input -> {before: the text shown before the edit began, dirty: typed since}
  const state = new WeakMap();
  function track(el) {
    let st = state.get(el);
    if (!st) state.set(el, (st = { before: el.value, dirty: false }));
    return st;
  }
  window.__psmcNumberEntry = { commits: 0 };

  function isNumberBox(el) {
    return el instanceof HTMLInputElement && !!el.closest(".mantine-NumberInput-root");
  }

  function parse(text) {
    const s = text.trim().replace(/\u2212/g, "-").replace(/[\s_]/g, "");
    if (!/^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$/.test(s)) return null;
    const v = Number(s);
    return Number.isFinite(v) ? v : null;
  }

  function digits(v) {
    // plain decimal digits (no exponent) that Mantine's number format keeps as they are
    return v.toLocaleString("en-US", { useGrouping: false, maximumFractionDigits: 20 });
  }

  const setNative = Object.getOwnPropertyDescriptor(HTMLInputElement.prototype, "value").set;

  function say(el, text) {
    const r = el.getBoundingClientRect();
    const note = document.createElement("div");
    note.className = "psmc-entry-note";
    note.textContent = text;
    note.style.cssText =
      "position:fixed;z-index:10000;background:#fff3bf;color:#5c3c00;" +
      "border:1px solid #f08c00;" +
      "border-radius:4px;padding:2px 6px;font:12px sans-serif;max-width:320px;" +
      `left:${Math.max(4, r.right - 320)}px;top:${r.bottom + 4}px`;
    document.body.appendChild(note);
    setTimeout(() => note.remove(), 4000);
  }

  function restore(el) {
    const st = state.get(el);
    if (!st) return;
    setNative.call(el, st.before);
    st.dirty = false;
  }

  function commit(el) {
    const st = state.get(el);
    if (!st || !st.dirty) return;
    st.dirty = false;
    const text = el.value;
    if (text === st.before) return;
    const v = parse(text);
    if (v === null) {
      restore(el);
      say(el, `not a number: "${text.trim()}"; kept ${st.before}`);
      return;
    }
    st.before = digits(v); // until the server answers: a refusal puts its value back
    setNative.call(el, st.before);
    window.__psmcNumberEntry.commits += 1;
    const ev = new Event("input", { bubbles: true });
    ev[PASS] = true;
    el.dispatchEvent(ev);
  }

  window.addEventListener(
    "focusin",
    (e) => {
      if (isNumberBox(e.target)) state.set(e.target, { before: e.target.value, dirty: false });
    },
    true,
  );
  // The first edit after a commit (or after the server put a value back) remembers the
  // text React showed then: "beforeinput" comes before the text changes.
  window.addEventListener(
    "beforeinput",
    (e) => {
      if (!isNumberBox(e.target)) return;
      const st = track(e.target);
      if (!st.dirty) st.before = e.target.value;
      e.stopPropagation();
    },
    true,
  );
  // "change" too: the browser fires it on blur with the raw text ("2.5e4"), which Mantine
  // would parse without its "e" (2) before this script's commit on "focusout".
  for (const type of ["input", "change"]) {
    window.addEventListener(
      type,
      (e) => {
        if (!isNumberBox(e.target) || e[PASS]) return;
        e.stopPropagation();
        if (type === "input") track(e.target).dirty = true;
      },
      true,
    );
  }
  for (const type of ["keydown", "keypress", "keyup"]) {
    window.addEventListener(
      type,
      (e) => {
        const el = e.target;
        if (!isNumberBox(el)) return;
        if (e.key === "ArrowUp" || e.key === "ArrowDown") {
          if (type === "keydown") track(el).dirty = false;
          return; // stepping stays live (Mantine handles it)
        }
        e.stopPropagation();
        if (type !== "keydown") return;
        if (e.key === "Enter") {
          e.preventDefault();
          commit(el);
        } else if (e.key === "Escape") {
          restore(el);
        }
      },
      true,
    );
  }
  window.addEventListener(
    "focusout",
    (e) => {
      const el = e.target;
      if (!isNumberBox(el)) return;
      commit(el);
      // Mantine clamps to [min, max] on blur and would send the clamped value, a value
      // nobody typed: the server's refusal (and its message) must win, so React does not
      // see this blur.
      e.stopPropagation();
    },
    true,
  );
})();
"""

#: The slider's companion box is 3 rem wide in viser (100000 shows as "10000(").
STYLE = (
    "<style>.mantine-Slider-root ~ .mantine-NumberInput-root"
    "{width:4.8rem !important;min-width:4.8rem}</style>"
)


def element_html() -> str:
    """The HTML that installs the script (idempotent in the page: once per tab)."""
    return (f'{STYLE}<img alt="" src="data:," style="display:none" '
            f'onerror="{html.escape(SCRIPT)}">')


def install(gui):
    """Add the element to ``gui`` (a viser GUI API) and return its handle."""
    return gui.add_html(element_html())
