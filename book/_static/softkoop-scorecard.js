// softkoop book: the scorecard page (book/build.py puts <div class="sk-scorecard-controls"> above the chapter
// sections). Each chapter section (an <h2> section) gets a fold button; a filter shows only the rows of one
// verdict (class of the verdict cell: sk-holds, sk-fails, sk-far; anything else: no claim judged). A link to a
// folded section (the summary table's chapter links) unfolds it. Other pages have no controls and are untouched.
(function () {
  var KINDS = [["all", "all rows"], ["holds", "\u2714 holds"], ["fails", "\u2718 does not hold"],
               ["none", "\u2014 no claim"], ["far", "\u26a0 > 2\u00d7 off"]];
  function kindOf(tr) {
    if (tr.querySelector("td.sk-holds")) return "holds";
    if (tr.querySelector("td.sk-fails")) return "fails";
    return tr.querySelector("td.sk-far") ? "far" : "none";
  }
  function fold(section, folded) {
    section.classList.toggle("sk-folded", folded);
    var b = section.querySelector(":scope > .sk-fold");
    if (b) { b.setAttribute("aria-expanded", String(!folded)); b.textContent = folded ? "show" : "hide"; }
  }
  function init() {
    var bar = document.querySelector(".sk-scorecard-controls");
    if (!bar || bar.dataset.ready) return;
    bar.dataset.ready = "1";
    var root = bar.closest("section") || document.body;
    var sections = Array.prototype.filter.call(root.querySelectorAll("section"), function (s) {
      return s.firstElementChild && s.firstElementChild.tagName === "H2";
    });
    var rows = [];
    sections.forEach(function (s) {
      var b = document.createElement("button");
      b.type = "button"; b.className = "sk-fold";
      b.addEventListener("click", function () { fold(s, !s.classList.contains("sk-folded")); });
      s.firstElementChild.insertAdjacentElement("afterend", b);
      fold(s, false);
      s.querySelectorAll("table.sk-table tbody tr").forEach(function (tr) {
        tr.dataset.verdict = kindOf(tr); rows.push(tr);
      });
    });
    var count = document.createElement("span");
    count.className = "sk-count";
    function show(kind) {
      var n = 0;
      rows.forEach(function (tr) {
        var on = kind === "all" || tr.dataset.verdict === kind || (kind === "none" && tr.dataset.verdict === "far");
        tr.hidden = !on; if (on) n += 1;
      });
      sections.forEach(function (s) {
        var any = s.querySelector("table.sk-table tbody tr:not([hidden])");
        s.classList.toggle("sk-no-rows", !any);
      });
      bar.querySelectorAll("button[data-kind]").forEach(function (b) {
        b.setAttribute("aria-pressed", String(b.dataset.kind === kind));
      });
      count.textContent = n + " of " + rows.length + " rows";
    }
    var label = document.createElement("span");
    label.textContent = "Show: ";
    bar.appendChild(label);
    KINDS.forEach(function (k) {
      var b = document.createElement("button");
      b.type = "button"; b.dataset.kind = k[0]; b.textContent = k[1];
      b.addEventListener("click", function () { show(k[0]); });
      bar.appendChild(b);
    });
    [["fold all", true], ["unfold all", false]].forEach(function (f) {
      var b = document.createElement("button");
      b.type = "button"; b.className = "sk-fold-all"; b.textContent = f[0];
      b.addEventListener("click", function () { sections.forEach(function (s) { fold(s, f[1]); }); });
      bar.appendChild(b);
    });
    bar.appendChild(count);
    show("all");
    function reveal() {
      var id = decodeURIComponent(location.hash.slice(1));
      var el = id && document.getElementById(id);
      var s = el && el.closest("section.sk-folded");
      if (s) fold(s, false);
    }
    window.addEventListener("hashchange", reveal);
    reveal();
  }
  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init); else init();
})();
