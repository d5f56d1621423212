// The live view's page: one HTML document with its style and script inline, so it needs nothing
// but this monitor (no CDN, no other file). It draws in an SVG whose user units are floor metres
// (x right, y up: SVG y = -floor y), so each marker's cx / cy are its floor position, also kept in
// the marker's data-x-m / data-y-m with the pose stamp (data-stamp-ns) for a test to read.
// The <body> carries data-polls (successful polls of /state.json), data-updates (the monitor's
// update counter of the last poll) and data-now-s (the monitor's clock at that poll).

#include "emloc/monitor/live_view.h"

namespace emloc::monitor {

const std::string& LiveViewPage() {
  static const std::string page = R"HTML(<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>EM-LOC live view</title>
<style>
body { font: 13px sans-serif; margin: 0; background: #f4f4f2; color: #222; }
header { padding: 6px 10px; background: #2b3a4a; color: #fff; }
header .stale { color: #ffb347; font-weight: bold; }
#view { width: 100%; height: 70vh; background: #fff; display: block; }
table { border-collapse: collapse; margin: 6px 10px; }
td, th { padding: 2px 8px; text-align: left; border-bottom: 1px solid #ddd; }
.st-localized { color: #1a7f37; } .st-coarse { color: #b26b00; } .st-lost, .st-silent { color: #c62828; }
</style></head>
<body data-polls="0" data-updates="-1" data-now-s="0">
<header><b>EM-LOC live view</b> &middot; <span id="source">map: loading</span> &middot;
<span id="info">waiting for the monitor</span></header>
<svg id="view" xmlns="http://www.w3.org/2000/svg" viewBox="-10 -10 20 20" preserveAspectRatio="xMidYMid meet">
<g id="map"><path id="edges" fill="none" stroke="#9ab" /><path id="points" fill="none" stroke="#bbb" />
<g id="nodes"></g></g><g id="scale"></g><g id="devices"></g></svg>
<table><thead><tr><th>device</th><th>status</th><th>localiser says</th><th>floor x, y (m)</th><th>1&sigma; ellipse (m)</th>
<th>pose age</th><th>last 6-DoF fix</th><th>poses (invalid)</th></tr></thead><tbody id="rows"></tbody></table>
<script>
"use strict";
const colours = ["#1565c0", "#c2185b", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f", "#5d4037", "#283593"];
const ns = "http://www.w3.org/2000/svg";
let bounds = null, unit = 0.5, lastGood = 0, mapRevision = -1;
function grow(x, y) {
  if (!bounds) bounds = { x0: x, x1: x, y0: y, y1: y };
  bounds.x0 = Math.min(bounds.x0, x); bounds.x1 = Math.max(bounds.x1, x);
  bounds.y0 = Math.min(bounds.y0, y); bounds.y1 = Math.max(bounds.y1, y);
}
function fit() {
  if (!bounds) return;
  const w = Math.max(bounds.x1 - bounds.x0, 4), h = Math.max(bounds.y1 - bounds.y0, 4);
  const m = 0.08 * Math.max(w, h);
  const cx = (bounds.x0 + bounds.x1) / 2, cy = (bounds.y0 + bounds.y1) / 2;
  document.getElementById("view").setAttribute("viewBox",
    [cx - w / 2 - m, -cy - h / 2 - m, w + 2 * m, h + 2 * m].map(v => v.toFixed(3)).join(" "));
  unit = Math.max(w, h) / 120;
  // A scale bar of a round length, about a fifth of the width, bottom left.
  const len = [1, 2, 5, 10, 20, 50, 100, 200, 500].find(l => l >= w / 6) || 1000;
  const g = document.getElementById("scale");
  g.replaceChildren();
  const x0 = bounds.x0, y0 = -bounds.y0 + m * 0.6;
  el("path", { d: "M" + x0 + " " + y0 + "h" + len, stroke: "#333", "stroke-width": unit * 0.4 }, g);
  el("text", { x: x0, y: y0 - unit, "font-size": unit * 3, fill: "#333" }, g).textContent = len + " m";
}
function el(name, attrs, parent) {
  const e = document.createElementNS(ns, name);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}
function fmt(v, d) { return v === null || v === undefined ? "-" : Number(v).toFixed(d); }
async function loadMap() {
  try {
    const m = await (await fetch("map.json", { cache: "no-store" })).json();
    mapRevision = m.revision;
    document.body.setAttribute("data-map-revision", m.revision);
    document.body.setAttribute("data-map-nodes", m.nodes.length);
    document.getElementById("source").textContent = "map: " + m.source;
    for (const n of m.nodes) grow(n.xy_m[0], n.xy_m[1]);
    for (const p of m.points_m) grow(p[0], p[1]);
    fit();
    document.getElementById("points").setAttribute("d",
      m.points_m.map(p => "M" + p[0].toFixed(2) + " " + (-p[1]).toFixed(2) + "h0.001").join(""));
    document.getElementById("points").setAttribute("stroke-width", unit * 0.6);
    document.getElementById("points").setAttribute("stroke-linecap", "round");
    document.getElementById("edges").setAttribute("d", m.edges.map(e => {
      const a = m.nodes[e[0]].xy_m, b = m.nodes[e[1]].xy_m;
      return "M" + a[0] + " " + (-a[1]) + "L" + b[0] + " " + (-b[1]);
    }).join(""));
    document.getElementById("edges").setAttribute("stroke-width", unit * 0.25);
    const g = document.getElementById("nodes");
    while (g.firstChild) g.removeChild(g.firstChild);  // a new revision replaces the old nodes
    for (const n of m.nodes) {
      el("circle", { cx: n.xy_m[0], cy: -n.xy_m[1], r: unit * 0.5, fill: "#7a8fa3", "data-node": n.id }, g);
    }
  } catch (e) {
    document.getElementById("source").textContent = "map: unavailable (" + e + ")";
  }
}
function drawDevices(s) {
  const g = document.getElementById("devices");
  const rows = document.getElementById("rows");
  let refit = false;
  s.devices.forEach((d, i) => {
    const colour = colours[i % colours.length];
    const id = "dev-" + d.device;
    let marker = document.getElementById(id);
    let row = document.getElementById("row-" + d.device);
    if (!row) {
      row = document.createElement("tr");
      row.id = "row-" + d.device;
      rows.appendChild(row);
    }
    const fix = d.last_fix ? ("age " + fmt(d.last_fix.age_s, 1) + " s, " + d.last_fix.inliers + " inliers" +
      (d.last_fix.nearest_node !== null ? ", node " + d.last_fix.nearest_node : "")) : "none";
    const cells = [d.device, d.status, d.status_message || "-", "-", "-", "-", fix,
                   d.poses + " (" + d.invalid_poses + ")"];
    if (!d.pose) {
      // Nothing to draw: no pose yet, or the last one was not finite.
      if (marker) marker.remove();
      cells[3] = "not drawn: " + d.pose_problem;
      row.setAttribute("data-drawn", "false");
    } else {
      const x = d.pose.floor_m[0], y = d.pose.floor_m[1];
      if (!bounds || x < bounds.x0 || x > bounds.x1 || y < bounds.y0 || y > bounds.y1) { grow(x, y); refit = true; }
      if (!marker) {
        marker = el("g", { id: id, class: "device" }, g);
        el("ellipse", { fill: colour, "fill-opacity": 0.18, stroke: colour }, marker);
        el("circle", { fill: colour, stroke: "#fff" }, marker);
        el("text", { fill: colour }, marker);
      }
      const e = d.pose.ellipse_m;
      const ell = marker.querySelector("ellipse"), dot = marker.querySelector("circle");
      const text = marker.querySelector("text");
      ell.setAttribute("cx", x); ell.setAttribute("cy", -y);
      ell.setAttribute("rx", e ? Math.max(e.major, 0.001) : 0); ell.setAttribute("ry", e ? Math.max(e.minor, 0.001) : 0);
      ell.setAttribute("transform", e ? "rotate(" + (-e.angle_rad * 180 / Math.PI) + " " + x + " " + (-y) + ")" : "");
      ell.setAttribute("stroke-width", unit * 0.2);
      dot.setAttribute("cx", x); dot.setAttribute("cy", -y); dot.setAttribute("r", unit * 1.2);
      dot.setAttribute("stroke-width", unit * 0.3);
      // Labels stacked by device, so markers close together stay readable.
      text.setAttribute("x", x + unit * 2); text.setAttribute("y", -y - unit * (2 + 4 * i));
      text.setAttribute("font-size", unit * 3.5);
      text.textContent = d.device + " " + d.status + (d.last_fix ? ", fix " + fmt(d.last_fix.age_s, 1) + " s ago" : "");
      marker.setAttribute("data-device", d.device);
      marker.setAttribute("data-x-m", x); marker.setAttribute("data-y-m", y);
      marker.setAttribute("data-stamp-ns", d.pose.stamp_ns);
      marker.setAttribute("data-status", d.status);
      cells[3] = fmt(x, 2) + ", " + fmt(y, 2);
      cells[4] = e ? fmt(e.major, 2) + " x " + fmt(e.minor, 2) : "-";
      cells[5] = fmt(d.pose.age_s, 1) + " s";
      row.setAttribute("data-drawn", "true");
    }
    row.replaceChildren(...cells.map((c, k) => {
      const td = document.createElement("td");
      td.textContent = c;
      if (k === 1) td.className = "st-" + d.status;
      return td;
    }));
  });
  if (refit) fit();
}
async function poll() {
  try {
    const s = await (await fetch("state.json", { cache: "no-store" })).json();
    // The monitor took another map (the map_server's arrived, or a new version of it).
    if (s.map_revision !== mapRevision) await loadMap();
    drawDevices(s);
    const b = document.body;
    b.setAttribute("data-polls", Number(b.getAttribute("data-polls")) + 1);
    b.setAttribute("data-updates", s.updates);
    b.setAttribute("data-now-s", s.now_s);
    lastGood = Date.now();
    document.getElementById("info").textContent = "update " + s.updates + ", " +
      new Date(s.now_s * 1000).toLocaleTimeString();
    document.getElementById("info").className = "";
  } catch (e) {
    const info = document.getElementById("info");
    info.textContent = "monitor unreachable" + (lastGood ? " since " + new Date(lastGood).toLocaleTimeString() : "");
    info.className = "stale";
  }
  setTimeout(poll, 400);
}
loadMap().then(poll);
</script></body></html>
)HTML";
  return page;
}

}  // namespace emloc::monitor
