/* geotrack report: the page of one output set, drawn with MapLibre GL JS from inline data only.
 *
 * Every source is inline GeoJSON or an image given as a data URI; the style names no
 * glyphs, sprites or tiles, and no layer draws text, so nothing is fetched. Heights
 * (fill-extrusion base/height) are metres over the page's datum (the lowest ground of the
 * map). 3-D lines (orbits, tracks, lines of sight) are thin ribbons extruded between the
 * heights of their ends. After several targets a flight has every target's track and
 * estimate and the groups of every replan (each UAV and target drawn in its group's colour
 * at that time, regroupings marked on the timeline). window.geotrackReport exposes the map
 * and the player (tests).
 */
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("report-data").textContent);
  var api = { data: D, ready: false, map: null, frame: 0, flight: null };
  window.geotrackReport = api;

  var M_PER_DEG_LAT = 110574.0;
  var COLOURS = { centred: "#7f7f7f", paper: "#1f77b4", global: "#2ca02c", "visibility-volume": "#9467bd",
    horizon: "#d62728", oracle: "#ff7f0e", "oracle-path": "#8c564b" };
  var UAV_COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"];
  var SEEN = "#1a9850", BLOCKED = "#d73027", UNKNOWN = "#888888";

  function el(tag, attrs, text) {
    var e = document.createElement(tag);
    Object.keys(attrs || {}).forEach(function (k) { e.setAttribute(k, attrs[k]); });
    if (text !== undefined) e.textContent = text;
    return e;
  }

  // ------------------------------------------------------------------ text parts
  document.getElementById("title").textContent = D.title;
  document.getElementById("folder").textContent = D.folder + " (geotrack " + D.version + ")";
  document.getElementById("headline").textContent = (D.headline || []).join("\n");
  (D.notes || []).forEach(function (n) { document.getElementById("notes").appendChild(el("li", {}, n)); });
  var blocks = document.getElementById("blocks");
  (D.blocks || []).forEach(function (b) {
    if (b.heading !== undefined) blocks.appendChild(el("h2", {}, b.heading));
    else if (b.text !== undefined) blocks.appendChild(el("p", {}, b.text));
    else {
      var t = el("table"), tr = el("tr");
      b.columns.forEach(function (c) { tr.appendChild(el("th", {}, c)); });
      t.appendChild(tr);
      b.rows.forEach(function (r) {
        var row = el("tr");
        r.forEach(function (c) { row.appendChild(el("td", {}, c)); });
        t.appendChild(row);
      });
      blocks.appendChild(t);
    }
  });
  var images = document.getElementById("images");
  (D.images || []).forEach(function (im) {
    var f = el("figure");
    f.appendChild(el("img", { src: im.url, alt: im.title }));
    f.appendChild(el("figcaption", {}, im.title));
    images.appendChild(f);
  });

  var plan = D.plan || null, tracks = D.tracks || null, raster = D.raster || (plan && plan.visibility) || null;
  if (!D.map && !plan && !tracks && !raster) { api.ready = true; return; }
  document.getElementById("map-section").hidden = false;

  // ------------------------------------------------------------------ geometry helpers
  function metresPerDegLon(lat) { return M_PER_DEG_LAT * Math.cos(lat * Math.PI / 180); }
  function square(p, side) {  // [lon, lat] centre, side (m) -> closed ring
    var dx = side / 2 / metresPerDegLon(p[1]), dy = side / 2 / M_PER_DEG_LAT;
    return [[p[0] - dx, p[1] - dy], [p[0] + dx, p[1] - dy], [p[0] + dx, p[1] + dy], [p[0] - dx, p[1] + dy], [p[0] - dx, p[1] - dy]];
  }
  function box(p, side, base, top, props) {
    return { type: "Feature", geometry: { type: "Polygon", coordinates: [square(p, side)] },
      properties: Object.assign({ base: base, top: top }, props || {}) };
  }
  function ribbon(a, b, width, props) {  // 3-D segment [lon, lat, h] -> thin extruded quad
    var k = metresPerDegLon((a[1] + b[1]) / 2);
    var ex = (b[0] - a[0]) * k, ny = (b[1] - a[1]) * M_PER_DEG_LAT, len = Math.hypot(ex, ny);
    var ox, oy;
    if (len < 1e-6) { ox = width / 2; oy = 0; } else { ox = -ny / len * width / 2; oy = ex / len * width / 2; }
    var dlon = ox / k, dlat = oy / M_PER_DEG_LAT;
    var ring = [[a[0] + dlon, a[1] + dlat], [b[0] + dlon, b[1] + dlat], [b[0] - dlon, b[1] - dlat], [a[0] - dlon, a[1] - dlat], [a[0] + dlon, a[1] + dlat]];
    var lo = Math.min(a[2], b[2]), hi = Math.max(a[2], b[2]);
    return { type: "Feature", geometry: { type: "Polygon", coordinates: [ring] },
      properties: Object.assign({ base: lo - width / 2, top: hi + width / 2 }, props || {}) };
  }
  function ribbons(coords, width, props, perSegment) {
    var out = [];
    for (var i = 1; i < coords.length; i++) {
      out.push(ribbon(coords[i - 1], coords[i], width, Object.assign({}, props, perSegment ? perSegment(i) : {})));
    }
    return out;
  }
  function fc(features) { return { type: "FeatureCollection", features: features }; }
  function point(p, props) { return { type: "Feature", geometry: { type: "Point", coordinates: [p[0], p[1]] }, properties: props || {} }; }
  function flat(coords) { return coords.map(function (c) { return [c[0], c[1]]; }); }

  // ------------------------------------------------------------------ bounds
  var bounds = D.map ? D.map.bounds : null;
  if (!bounds) {
    var pts = [];
    if (raster) pts = pts.concat(raster.coordinates);
    if (plan) plan.orbits.forEach(function (o) { pts = pts.concat(o.coords); });
    if (tracks) tracks.flights.forEach(function (f) { (f.targets || [f.target]).forEach(function (t) { pts = pts.concat(t); }); f.uavs.forEach(function (u) { pts = pts.concat(u); }); });
    var lons = pts.map(function (p) { return p[0]; }), lats = pts.map(function (p) { return p[1]; });
    bounds = [[Math.min.apply(null, lons), Math.min.apply(null, lats)], [Math.max.apply(null, lons), Math.max.apply(null, lats)]];
  }

  // ------------------------------------------------------------------ style
  var sources = {}, layers = [{ id: "background", type: "background", paint: { "background-color": "#e8e6e1" } }];
  var groups = [];  // [{name, layers: [...]}] for the switches
  function group(name, ids) { groups.push({ name: name, layers: ids }); }
  var extrude = function (colour, opacity) {
    return { "fill-extrusion-color": colour, "fill-extrusion-base": ["get", "base"],
      "fill-extrusion-height": ["get", "top"], "fill-extrusion-opacity": opacity === undefined ? 1 : opacity };
  };

  if (D.map && D.map.ground) {
    sources.ground = { type: "image", url: D.map.ground.url, coordinates: D.map.ground.coordinates };
    layers.push({ id: "ground", type: "raster", source: "ground", paint: { "raster-opacity": 1, "raster-fade-duration": 0 } });
    group(D.map.ground.kind === "basemap" ? "Basemap" : "Terrain (hillshade)", ["ground"]);
  }
  if (raster) {
    sources.visibility = { type: "image", url: raster.url, coordinates: raster.coordinates };
    layers.push({ id: "visibility", type: "raster", source: "visibility", paint: { "raster-opacity": 0.75, "raster-fade-duration": 0, "raster-resampling": "nearest" } });
    group("Visibility map", ["visibility"]);
  }
  if (plan && plan.samples) {
    sources.samples = { type: "geojson", data: fc(plan.samples.map(function (s) { return point(s, { share: s[2] }); })) };
    layers.push({ id: "samples", type: "circle", source: "samples", paint: {
      "circle-radius": 2.6, "circle-stroke-width": 0.4, "circle-stroke-color": "#333",
      "circle-color": ["interpolate", ["linear"], ["get", "share"], 0, BLOCKED, 0.5, "#fee08b", 1, SEEN] } });
    group("Target samples (share seen)", ["samples"]);
  }
  var heightRange = D.map ? D.map.height_range : [0, 0];
  var hLo = heightRange[0], hHi = Math.max(heightRange[1], heightRange[0] + 1);
  var BUILDING_RAMP = ["#fff5d6", "#fdb863", "#e66101", "#7b3294"];
  if (D.map) {
    sources.buildings = { type: "geojson", data: D.map.buildings };
    var stops = ["interpolate", ["linear"], ["get", "height"]];
    BUILDING_RAMP.forEach(function (c, i) { stops.push(hLo + (hHi - hLo) * i / (BUILDING_RAMP.length - 1), c); });
    layers.push({ id: "buildings", type: "fill-extrusion", source: "buildings", paint: extrude(stops, 0.85) });
    group("Buildings (3-D)", ["buildings"]);
  }
  if (plan) {
    var orbitFeatures = [], orbitFlat = [];
    plan.orbits.forEach(function (o) {
      var colour = o.colour || (o.kind === "orbit" ? UAV_COLOURS[o.uav % UAV_COLOURS.length] : "#555555");
      var props = { colour: colour, kind: o.kind };
      orbitFeatures = orbitFeatures.concat(ribbons(o.coords, o.kind === "orbit" ? 2.5 : 1.2, props));
      orbitFlat.push({ type: "Feature", geometry: { type: "LineString", coordinates: flat(o.coords) }, properties: props });
    });
    sources.orbits = { type: "geojson", data: fc(orbitFeatures) };
    sources["orbits-ground"] = { type: "geojson", data: fc(orbitFlat) };
    sources["plan-points"] = { type: "geojson", data: fc(plan.points.map(function (p) { return point(p.coords, { kind: p.kind, uav: p.uav, ring: p.colour || "#000" }); })) };
    layers.push({ id: "orbits-ground", type: "line", source: "orbits-ground", paint: { "line-color": ["get", "colour"], "line-width": 1.2, "line-opacity": 0.6, "line-dasharray": [2, 2] } });
    layers.push({ id: "orbits", type: "fill-extrusion", source: "orbits", paint: extrude(["get", "colour"], 0.95) });
    layers.push({ id: "plan-points", type: "circle", source: "plan-points", paint: {
      "circle-radius": ["match", ["get", "kind"], "target", 6, "centre", 4, 4],
      "circle-color": ["match", ["get", "kind"], "target", "#000000", "centre", "#ffffff", "#ffcc00"],
      "circle-stroke-width": 1.5, "circle-stroke-color": ["get", "ring"] } });
    group("Orbits and UAV starts", ["orbits-ground", "orbits", "plan-points"]);
  }
  var severalTargets = !!(tracks && tracks.flights.length && tracks.flights[0].targets);
  if (tracks && tracks.flights.length) {
    ["trail-ground", "trail", "uav-boxes", "uav-markers", "target-box", "target-marker", "sight"].forEach(function (id) {
      sources[id] = { type: "geojson", data: fc([]) };
    });
    if (severalTargets) {
      sources["target-tracks"] = { type: "geojson", data: fc([]) };
      sources["target-estimates"] = { type: "geojson", data: fc([]) };
      layers.push({ id: "target-tracks", type: "line", source: "target-tracks", paint: { "line-color": ["get", "colour"], "line-width": 3, "line-opacity": 0.9 } });
      layers.push({ id: "target-estimates", type: "line", source: "target-estimates", paint: { "line-color": ["get", "colour"], "line-width": 1.5, "line-dasharray": [2, 1.5] } });
      group("Targets' tracks (solid) and estimates (dashed)", ["target-tracks", "target-estimates"]);
    }
    layers.push({ id: "trail-ground", type: "line", source: "trail-ground", paint: { "line-color": ["get", "colour"], "line-width": 1, "line-opacity": 0.5 } });
    layers.push({ id: "trail", type: "fill-extrusion", source: "trail", paint: extrude(["get", "colour"], 0.9) });
    layers.push({ id: "sight", type: "fill-extrusion", source: "sight", paint: extrude(["get", "colour"], 0.9) });
    layers.push({ id: "target-box", type: "fill-extrusion", source: "target-box", paint: extrude("#111111", 1) });
    layers.push({ id: "uav-boxes", type: "fill-extrusion", source: "uav-boxes", paint: extrude(["get", "colour"], 1) });
    layers.push({ id: "target-marker", type: "circle", source: "target-marker", paint: { "circle-radius": 6, "circle-color": "#111", "circle-stroke-width": 2, "circle-stroke-color": ["coalesce", ["get", "colour"], "#fff"] } });
    layers.push({ id: "uav-markers", type: "circle", source: "uav-markers", paint: { "circle-radius": 5, "circle-color": ["get", "colour"], "circle-stroke-width": 1.5, "circle-stroke-color": "#fff" } });
    group("Flown tracks", ["trail-ground", "trail"]);
    group(severalTargets ? "UAVs and targets" : "UAVs and target", ["uav-boxes", "uav-markers", "target-box", "target-marker"]);
    group("Lines of sight (seen / blocked)", ["sight"]);
  }

  var map = new maplibregl.Map({
    container: "map", style: { version: 8, sources: sources, layers: layers },
    bounds: bounds, fitBoundsOptions: { padding: 40 }, maxPitch: 80, attributionControl: false,
    canvasContextAttributes: { antialias: true, preserveDrawingBuffer: true }
  });
  api.map = map;
  map.addControl(new maplibregl.NavigationControl({ visualizePitch: true }), "top-right");
  map.addControl(new maplibregl.ScaleControl({ unit: "metric", maxWidth: 140 }), "bottom-left");
  var north = document.getElementById("north");
  function turnNorth() { north.style.transform = "rotate(" + (-map.getBearing()) + "deg)"; }
  map.on("rotate", turnNorth);

  // ------------------------------------------------------------------ switches and legends
  var fieldset = document.getElementById("layers");
  api.groups = groups;
  groups.forEach(function (g, i) {
    var id = "layer-" + i, label = el("label", { for: id });
    var box = el("input", { type: "checkbox", id: id, "data-layers": g.layers.join(",") });
    box.checked = true;
    box.addEventListener("change", function () {
      g.layers.forEach(function (l) { map.setLayoutProperty(l, "visibility", box.checked ? "visible" : "none"); });
    });
    label.appendChild(box);
    label.appendChild(document.createTextNode(" " + g.name));
    fieldset.appendChild(label);
  });
  var legends = document.getElementById("legends");
  function gradientLegend(title, colours, lo, hi) {
    var d = el("div", { class: "legend" });
    d.appendChild(el("div", {}, title));
    var bar = el("div", { class: "bar" });
    bar.style.background = "linear-gradient(to right, " + colours.join(", ") + ")";
    d.appendChild(bar);
    var ends = el("div", { class: "ends" });
    ends.appendChild(el("span", {}, lo));
    ends.appendChild(el("span", {}, hi));
    d.appendChild(ends);
    legends.appendChild(d);
  }
  function swatchLegend(title, items) {
    var d = el("div", { class: "legend" });
    d.appendChild(el("div", {}, title));
    items.forEach(function (it) {
      var row = el("div"), s = el("span", { class: "swatch" });
      s.style.background = it[1];
      row.appendChild(s);
      row.appendChild(document.createTextNode(it[0]));
      d.appendChild(row);
    });
    legends.appendChild(d);
  }
  if (D.map) gradientLegend("Building height (m)", BUILDING_RAMP, hLo.toFixed(0), hHi.toFixed(0));
  if (raster) {
    var lg = raster.legend;
    gradientLegend("Visibility map: " + lg.label + " (" + raster.resolution_m + " m cells)", lg.colours, lg.min.toFixed(0), lg.max.toFixed(lg.max < 10 ? 1 : 0));
  }
  if (plan && plan.samples && !plan.targets) {
    gradientLegend("Target samples: share of the orbit seen (weighted mean " + (100 * plan.samples_mean).toFixed(1) + " %)", [BLOCKED, "#fee08b", SEEN], "0", "1");
  }
  if (plan && plan.samples && plan.targets) {  // several targets: each one's share of its group's orbit
    gradientLegend("Target samples: share of their group's orbit seen (weighted mean over the targets " + (100 * plan.samples_mean).toFixed(1) + " %)", [BLOCKED, "#fee08b", SEEN], "0", "1");
    swatchLegend("Groups: each target's fraction seen", plan.targets.map(function (t) {
      return [" " + t.id + " (group " + t.group + "): " + (100 * t.mean).toFixed(1) + " %", t.colour];
    }));
  }
  if (tracks && tracks.flights.length) {
    swatchLegend("Lines of sight", [["seen", SEEN], ["blocked (or out of range)", BLOCKED]].concat(
      tracks.flights[0].seen ? [] : [["not decided: no map", UNKNOWN]]));
    if (severalTargets) {
      legends.appendChild(el("div", { class: "legend" }, "Each group (its UAVs, their trails, its targets' rings and tracks) in its colour: " +
        "the groups of the replan in effect, in the order of their first target, coloured as plan.png and orbits.geojson colour a plan's groups. " +
        "Lines of sight: each UAV's to its group's targets, and to any other target it sees (a target counts as seen when any UAV sees it)."));
    }
  }
  if (D.map) {
    var note = el("div", { class: "legend" }, "Heights over " + D.map.datum_m.toFixed(1) + " m AMSL (the lowest ground shown).");
    legends.appendChild(note);
  }

  // ------------------------------------------------------------------ player
  function flightColour(f, uav) { return tracks.strategies.length > 1 ? (COLOURS[f.strategy] || UAV_COLOURS[uav % UAV_COLOURS.length]) : UAV_COLOURS[uav % UAV_COLOURS.length]; }
  function replanAt(f, i) {  // the groups in effect at frame i (the last replan at or before it)
    var at = null, t = f.times[i];
    (f.replans || []).forEach(function (r) { if (r.t <= t + 1e-9) at = r; });
    return at;
  }
  function groupOf(r, kind, index) {  // the group of UAV / target `index` in replan r
    if (!r) return null;
    for (var g = 0; g < r.groups.length; g++) if (r.groups[g][kind].indexOf(index) >= 0) return r.groups[g];
    return null;
  }
  function memberColour(f, i, kind, index) {
    var g = groupOf(replanAt(f, i), kind, index);
    return g ? g.colour : (kind === "uavs" ? flightColour(f, index) : "#111111");
  }
  function trailOf(coords, upto, colourAt) {  // ground lines of coords[0..upto], one per colour run
    var out = [], start = 0;  // a segment takes the colour of its first point's frame
    for (var j = 1; j <= upto; j++) {
      if (j === upto || colourAt(j) !== colourAt(start)) {
        out.push({ type: "Feature", geometry: { type: "LineString", coordinates: flat(coords.slice(start, j + 1)) }, properties: { colour: colourAt(start) } });
        start = j;
      }
    }
    return out;
  }
  function showTargets(f, i) {
    var tracksDrawn = [], estimatesDrawn = [], boxes = [], dots = [];
    f.targets.forEach(function (tr, t) {
      var colourAt = function (j) { return memberColour(f, j, "targets", t); };
      tracksDrawn = tracksDrawn.concat(trailOf(tr, i, colourAt));
      if (f.estimates) estimatesDrawn = estimatesDrawn.concat(trailOf(f.estimates[t], i, colourAt));
      var p = tr[i];
      boxes.push(box(p, 4, Math.max(0, p[2] - 1.5), p[2] + 1.5));
      dots.push(point(p, { target: f.target_ids[t], lon: p[0], lat: p[1], colour: colourAt(i) }));
    });
    map.getSource("target-tracks").setData(fc(tracksDrawn));
    map.getSource("target-estimates").setData(fc(estimatesDrawn));
    map.getSource("target-box").setData(fc(boxes));
    map.getSource("target-marker").setData(fc(dots));
  }
  function groupStates(f, i) {  // per group: its colour, targets, UAVs and which target is seen
    var r = replanAt(f, i), box = document.getElementById("fleet");
    box.textContent = "";
    (r ? r.groups : []).forEach(function (g) {
      var row = el("div", { class: "group" }), s = el("span", { class: "swatch" });
      s.style.background = g.colour;
      row.appendChild(s);
      var seen = g.targets.map(function (t) {  // seen by any UAV, as the metrics count it
        var by = f.uavs.map(function (u, k) { return k; }).filter(function (k) { return f.seen && f.seen[k][t][i]; });
        return f.target_ids[t] + (f.seen ? (by.length ? " seen by UAV " + by.join(", ") : " not seen") : "");
      });
      row.appendChild(document.createTextNode("UAV " + g.uavs.join(", ") + " on " + seen.join("; ")));
      box.appendChild(row);
    });
  }
  function showFrame(i) {
    var f = api.flight;
    if (!f) return;
    i = Math.max(0, Math.min(f.times.length - 1, i | 0));
    api.frame = i;
    if (f.targets) return showSeveral(f, i);
    var tgt = f.target[i], uavBoxes = [], uavDots = [], sight = [], trail = [], trailGround = [];
    f.uavs.forEach(function (u, k) {
      var p = u[i], colour = flightColour(f, k);
      uavBoxes.push(box(p, 7, p[2] - 3.5, p[2] + 3.5, { colour: colour }));
      uavDots.push(point(p, { uav: k, lon: p[0], lat: p[1], h: p[2], colour: colour }));
      var seen = f.seen ? f.seen[k][i] : null;
      var sc = seen === null ? UNKNOWN : (seen ? SEEN : BLOCKED), n = 24, pieces = [];
      for (var j = 0; j <= n; j++) {
        var t = j / n;
        pieces.push([tgt[0] + (p[0] - tgt[0]) * t, tgt[1] + (p[1] - tgt[1]) * t, tgt[2] + (p[2] - tgt[2]) * t]);
      }
      sight = sight.concat(ribbons(pieces, 1.0, { colour: sc, uav: k, seen: seen }));
      var upto = u.slice(0, i + 1);
      trail = trail.concat(ribbons(upto, 1.2, { colour: colour }));
      if (upto.length > 1) trailGround.push({ type: "Feature", geometry: { type: "LineString", coordinates: flat(upto) }, properties: { colour: colour } });
    });
    map.getSource("uav-boxes").setData(fc(uavBoxes));
    map.getSource("uav-markers").setData(fc(uavDots));
    map.getSource("target-box").setData(fc([box(tgt, 4, Math.max(0, tgt[2] - 1.5), tgt[2] + 1.5)]));
    map.getSource("target-marker").setData(fc([point(tgt, { lon: tgt[0], lat: tgt[1] })]));
    map.getSource("sight").setData(fc(sight));
    map.getSource("trail").setData(fc(trail));
    map.getSource("trail-ground").setData(fc(trailGround));
    slider.value = String(i);
    document.getElementById("clock").textContent = "t = " + f.times[i].toFixed(1) + " s of " + f.times[f.times.length - 1].toFixed(0) + " s";
    var states = f.uavs.map(function (u, k) {
      var s = f.seen ? (f.seen[k][i] ? "sees the target" : "blocked") : "–";
      return "UAV " + k + ": " + s + ", " + u[i][2].toFixed(0) + " m";
    });
    document.getElementById("fleet").textContent = states.join("; ");
  }
  function showSeveral(f, i) {  // several targets: each UAV and target in its group's colour
    var uavBoxes = [], uavDots = [], sight = [], trail = [], trailGround = [];
    var groups = replanAt(f, i);
    f.uavs.forEach(function (u, k) {
      var p = u[i], colourAt = function (j) { return memberColour(f, j, "uavs", k); }, colour = colourAt(i);
      uavBoxes.push(box(p, 7, p[2] - 3.5, p[2] + 3.5, { colour: colour }));
      uavDots.push(point(p, { uav: k, lon: p[0], lat: p[1], h: p[2], colour: colour }));
      var g = groupOf(groups, "uavs", k);
      f.targets.forEach(function (tr, t) {  // to its group's targets, and to any other it sees
        var tgt = tr[i], seen = f.seen ? f.seen[k][t][i] : null;
        if ((!g || g.targets.indexOf(t) < 0) && !seen) return;
        var sc = seen === null ? UNKNOWN : (seen ? SEEN : BLOCKED), n = 24, pieces = [];
        for (var j = 0; j <= n; j++) {
          var s = j / n;
          pieces.push([tgt[0] + (p[0] - tgt[0]) * s, tgt[1] + (p[1] - tgt[1]) * s, tgt[2] + (p[2] - tgt[2]) * s]);
        }
        sight = sight.concat(ribbons(pieces, 1.0, { colour: sc, uav: k, target: f.target_ids[t], seen: seen }));
      });
      var upto = u.slice(0, i + 1);
      trail = trail.concat(ribbons(upto, 1.2, {}, function (j) { return { colour: colourAt(j - 1) }; }));
      trailGround = trailGround.concat(trailOf(u, i, colourAt));
    });
    map.getSource("uav-boxes").setData(fc(uavBoxes));
    map.getSource("uav-markers").setData(fc(uavDots));
    map.getSource("sight").setData(fc(sight));
    map.getSource("trail").setData(fc(trail));
    map.getSource("trail-ground").setData(fc(trailGround));
    showTargets(f, i);
    slider.value = String(i);
    document.getElementById("clock").textContent = "t = " + f.times[i].toFixed(1) + " s of " + f.times[f.times.length - 1].toFixed(0) + " s";
    groupStates(f, i);
  }
  function markRegroupings(f) {  // the replans whose groups changed, as ticks under the slider
    var strip = document.getElementById("regroupings"), t0 = f.times[0], span = f.times[f.times.length - 1] - t0;
    strip.textContent = "";
    var changes = (f.replans || []).filter(function (r) { return r.regrouped; });
    strip.hidden = !f.replans;
    if (!f.replans) return;
    var bar = el("div", { class: "ticks" });
    changes.forEach(function (r) {
      var tick = el("span", { class: "tick", title: "regrouped at t = " + r.t.toFixed(1) + " s", "data-t": String(r.t) });
      tick.style.left = (span > 0 ? 100 * (r.t - t0) / span : 0) + "%";
      bar.appendChild(tick);
    });
    strip.appendChild(bar);
    strip.appendChild(el("div", {}, changes.length ? "regroupings at t = " + changes.map(function (r) { return r.t.toFixed(0); }).join(", ") + " s" : "no regrouping"));
  }
  var slider = document.getElementById("time"), playing = null;
  api.setFrame = showFrame;
  api.times = function () { return api.flight ? api.flight.times.slice() : []; };
  function chooseFlight(index) {
    api.flight = tracks.flights[index];
    slider.max = String(api.flight.times.length - 1);
    if (api.flight.targets) markRegroupings(api.flight);
    showFrame(Math.min(api.frame, api.flight.times.length - 1));
  }
  if (tracks && tracks.flights.length) {
    document.getElementById("player").hidden = false;
    var select = document.getElementById("flight");
    tracks.flights.forEach(function (f, i) {
      var label = (tracks.runs.length > 1 || tracks.n_runs > 1 ? "run " + f.run + ": " : "") + f.strategy;
      select.appendChild(el("option", { value: String(i) }, label));
    });
    if (tracks.n_runs > tracks.runs.length) {
      document.getElementById("fleet").textContent = "";
      document.getElementById("player").appendChild(el("div", {}, "first " + tracks.runs.length + " of " + tracks.n_runs + " runs shown"));
    }
    select.addEventListener("change", function () { chooseFlight(Number(select.value)); });
    slider.addEventListener("input", function () { showFrame(Number(slider.value)); });
    var play = document.getElementById("play");
    play.addEventListener("click", function () {
      if (playing) { clearInterval(playing); playing = null; play.textContent = "Play"; return; }
      play.textContent = "Pause";
      playing = setInterval(function () {
        var next = api.frame + 1;
        if (next >= api.flight.times.length) next = 0;
        showFrame(next);
      }, 100);
    });
  }

  map.on("load", function () {
    map.jumpTo({ pitch: 55, bearing: -20 });
    map.fitBounds(bounds, { padding: 40, pitch: 55, bearing: -20, duration: 0 });
    turnNorth();
    if (tracks && tracks.flights.length) chooseFlight(0);
    map.once("idle", function () { api.ready = true; });
  });
})();
