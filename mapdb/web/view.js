// The MOZARD web view (docs/api.md, "Web view"): the map from the /v1/map endpoints, drawn with
// Leaflet in the map's metric frame M (L.CRS.Simple: one unit = one metre, lat = y, lng = x), and,
// when mozardd serves the page, the pose, its covariance, the trajectory and the modalities'
// verdicts live from the SSE pose stream. Map-only when /v1/map/info says it is not live
// (mozard-map view).
'use strict';

const PALETTE = ['#8e44ad', '#16a085', '#c0392b', '#2c3e50', '#d35400', '#7f8c8d'];
const STYLE = {
  curb_spline: {color: '#e67e22', label: 'curb splines'},
  curb_points: {color: '#3d3d3d', label: 'raw curb points'},
  landmark: {color: '#2980b9', label: 'landmarks'},
  vertex: {color: '#27ae60', label: 'vertices'},
};
const CHI2_95_2D = 5.991;  // the covariance ellipse holds 95 % of the planar position

const $ = (id) => document.getElementById(id);
const xy = (p) => L.latLng(p[1], p[0]);  // M (x, y) -> Leaflet (lat, lng)

const canvas = L.canvas({padding: 0.3});  // many map elements
const svg = L.svg();                       // the few live shapes, addressable in the DOM
const map = L.map('map', {crs: L.CRS.Simple, minZoom: -6, maxZoom: 8, zoomSnap: 0.25,
                          renderer: canvas, center: [0, 0], zoom: 0});
map.attributionControl.setPrefix('<a href="https://leafletjs.com">Leaflet</a> · MOZARD');
L.control.scale({imperial: false, maxWidth: 160}).addTo(map);
const switcher = L.control.layers(null, null, {collapsed: false, position: 'topleft'}).addTo(map);

let limits = {max_box_edge_m: 2000};
let sessionNames = {};
const layers = [];  // {name, kind, color, group, box, request}

// Layer and session names come from the map: never markup.
function escapeHtml(text) {
  const div = document.createElement('div');
  div.textContent = text;
  return div.innerHTML;
}

function showError(message) {
  $('error').textContent = message ? message : '';
}

async function getJson(url) {
  const res = await fetch(url);
  const body = await res.json().catch(() => ({message: res.statusText}));
  if (!res.ok) throw new Error(url + ': ' + res.status + ' ' + body.message);
  return body;
}

// ---- map layers -------------------------------------------------------------------------------

// The swatches' colours are set from script (the page's CSP allows no inline style); the layer
// switch re-creates its entries whenever an overlay is added.
function paintSwatches() {
  document.querySelectorAll('.swatch[data-color]').forEach((s) => {
    s.style.background = s.dataset.color;
  });
}

function addOverlay(group, label, color) {
  group.addTo(map);
  switcher.addOverlay(group, `<span class="swatch" data-color="${color}"></span>${label}`);
  paintSwatches();
}

function addLayer(name, kind, color) {
  const layer = {name, kind, color, group: L.featureGroup(), box: null, resolution: 0, request: 0};
  const label = escapeHtml((STYLE[kind] && kind !== 'generic') ? STYLE[kind].label : name);
  addOverlay(layer.group, label, color);
  const item = document.createElement('li');
  item.dataset.layer = name;
  item.innerHTML = `<span class="swatch" data-color="${color}"></span>${label}: ` +
                   '<span class="count">–</span>';
  $('layer-counts').appendChild(item);
  paintSwatches();
  layer.group.on('click', (e) => {
    const info = e.layer.options.info;
    if (!info) return;
    const text = document.createElement('div');
    text.textContent = info;
    L.popup().setLatLng(e.latlng).setContent(text).openOn(map);
  });
  layers.push(layer);
}

function sessionOf(element) {
  return sessionNames[element.session] || ('session ' + element.session);
}

// One Leaflet shape per element, by kind (generic plugin layers: their bounding boxes).
function drawElement(layer, e) {
  const info = `${layer.name} #${e.id} · ${sessionOf(e)}`;
  const style = {color: layer.color, info};
  switch (layer.kind) {
    case 'curb_spline':
      return L.polyline(e.points.map(xy), {...style, weight: 2.5});
    case 'curb_points':  // a thinned point is darker the more points it stands for
      return L.featureGroup(e.points.map((p, i) => L.circleMarker(xy(p), {
        ...style, radius: 1.5, weight: 0,
        fillOpacity: Math.min(0.9, 0.1 + 0.08 * (e.weights ? e.weights[i] : 8))})));
    case 'landmark':
      return L.circleMarker(xy(e.position), {...style, radius: 2, weight: 0, fillOpacity: 0.7,
                                              info: info + ` · ${e.observations} observations`});
    default: {
      const lo = e.box_min, hi = e.box_max;
      if (hi[0] - lo[0] < 1 && hi[1] - lo[1] < 1) {  // a pole, a sign: a dot
        return L.circleMarker(xy([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2]),
                              {...style, radius: 3.5, weight: 1, fillOpacity: 0.9});
      }
      return L.rectangle([xy(lo), xy(hi)], {...style, weight: 1, fillOpacity: 0.25});
    }
  }
}

function drawVertex(layer, v) {
  return L.circleMarker(xy(v.position), {color: layer.color, radius: 1.5, weight: 0,
                                         fillOpacity: 0.8,
                                         info: `vertex · ${sessionOf(v)} · ${v.stamp_ns} ns`});
}

// The view, grown by `pad` of its size on each side, as a query box.
function viewBox(pad) {
  const b = map.getBounds();
  const w = b.getEast() - b.getWest(), h = b.getNorth() - b.getSouth();
  return {min_x: b.getWest() - pad * w, max_x: b.getEast() + pad * w,
          min_y: b.getSouth() - pad * h, max_y: b.getNorth() + pad * h};
}

function contains(outer, inner) {
  return outer.min_x <= inner.min_x && outer.max_x >= inner.max_x &&
         outer.min_y <= inner.min_y && outer.max_y >= inner.max_y;
}

// The view grown by half its size, but no edge over the server's limit.
function queryBox() {
  const box = viewBox(0.5);
  const cut = (lo, hi) => {
    const excess = (hi - lo - limits.max_box_edge_m) / 2;
    return excess > 0 ? [lo + excess, hi - excess] : [lo, hi];
  };
  [box.min_x, box.max_x] = cut(box.min_x, box.max_x);
  [box.min_y, box.max_y] = cut(box.min_y, box.max_y);
  return box;
}

// Raw curb points and vertices are thinned by the server to about two pixels.
function resolution() {
  return Math.max(0.05, 2 / Math.pow(2, map.getZoom()));
}

async function loadLayer(layer, box, res) {
  const request = ++layer.request;
  const q = ['min_x', 'min_y', 'max_x', 'max_y'].map((k) => `${k}=${box[k].toFixed(2)}`).join('&') +
            `&resolution=${res.toFixed(3)}`;
  const url = layer.kind === 'vertex' ? `/v1/map/vertices?${q}`
      : `/v1/map/elements?layer=${encodeURIComponent(layer.name)}&${q}`;
  const body = await getJson(url);
  if (request !== layer.request) return;  // a newer request is on its way
  const items = layer.kind === 'vertex' ? body.vertices : body.elements;
  layer.group.clearLayers();
  for (const item of items) {
    layer.group.addLayer(layer.kind === 'vertex' ? drawVertex(layer, item) : drawElement(layer, item));
  }
  layer.box = box;
  layer.resolution = res;
  const count = document.querySelector(`#layer-counts li[data-layer="${layer.name}"] .count`);
  count.textContent = items.length + (body.truncated ? ' (truncated: zoom in)' : '');
  count.parentElement.dataset.count = items.length;
}

// Loads what the view needs: layers whose loaded box does not cover the view.
async function refreshLayers() {
  const view = viewBox(0);
  const tooWide = view.max_x - view.min_x > limits.max_box_edge_m ||
                  view.max_y - view.min_y > limits.max_box_edge_m;
  $('note').textContent = tooWide
      ? `The view is wider than ${limits.max_box_edge_m} m: zoom in to load map elements.` : '';
  if (tooWide) return;
  const box = queryBox(), res = resolution();
  // Stale: the view left the loaded box, or zooming in asks for finer points than were loaded.
  const stale = layers.filter((l) => map.hasLayer(l.group) &&
      !(l.box && contains(l.box, view) && l.resolution <= 1.5 * res));
  try {
    await Promise.all(stale.map((l) => loadLayer(l, box, res)));
    showError('');
  } catch (err) {
    showError(err.message);
  }
  // Ready (for a reader of the DOM, such as the browser test) once every shown layer is drawn.
  if (layers.every((l) => !map.hasLayer(l.group) || l.box)) document.body.dataset.ready = '1';
}

async function loadMap() {
  const info = await getJson('/v1/map/info');
  limits = info.limits;
  sessionNames = Object.fromEntries(info.sessions.map((s) => [s.id, s.name]));
  const n = info.sessions.length;
  $('map-name').textContent = `map “${info.name}” · ${n} session${n === 1 ? '' : 's'}` +
      (info.geo_reference ? ` · origin ${info.geo_reference.latitude_deg.toFixed(5)}°, ` +
                            `${info.geo_reference.longitude_deg.toFixed(5)}°` : '');
  const rows = $('sessions').querySelector('tbody');
  for (const s of info.sessions) {
    const tr = rows.insertRow();
    for (const v of [s.name, s.date, s.vertices, s.elements]) tr.insertCell().textContent = v;
  }
  const list = await getJson('/v1/map/layers');
  let generic = 0;
  for (const l of list.layers) {
    addLayer(l.name, l.kind, l.kind === 'generic' ? PALETTE[generic++ % PALETTE.length]
                                                  : STYLE[l.kind].color);
  }
  addLayer('vertices', 'vertex', STYLE.vertex.color);
  if (info.extent) {
    map.fitBounds([xy(info.extent.min), xy(info.extent.max)]);
  }
  map.on('moveend overlayadd', refreshLayers);
  return info;
}

// ---- the live pose ----------------------------------------------------------------------------

const live = {
  trajectory: L.polyline([], {renderer: svg, className: 'trajectory', color: '#1f6feb',
                              weight: 2, interactive: false}),
  ellipse: L.polygon([], {renderer: svg, className: 'pose-ellipse', color: '#d7263d',
                          weight: 1.5, fillOpacity: 0.15, interactive: false}),
  heading: L.polygon([], {renderer: svg, className: 'pose-heading', color: '#d7263d',
                          weight: 1, fillOpacity: 0.9, interactive: false}),
  marker: null,
  pose: L.layerGroup(),  // the marker, the heading and the ellipse
  lastStamp: -1,
  latest: null,      // {sequence, report}
  modalities: {},    // plugin -> its newest entry, with the frame's stamp
  pending: false,
  centred: false,
};

function addToTrajectory(stamp, position) {
  if (stamp < live.lastStamp) return;
  const point = xy(position);
  const points = live.trajectory.getLatLngs();
  if (stamp === live.lastStamp && points.length) {  // a newer report of the same stamp wins
    points[points.length - 1] = point;
    live.trajectory.setLatLngs(points);
  } else {
    live.trajectory.addLatLng(point);
  }
  live.lastStamp = stamp;
}

function onReport(sequence, report) {
  live.latest = {sequence, report};
  for (const p of report.plugins) live.modalities[p.plugin] = {...p, stamp_ns: report.stamp_ns};
  if (report.has_pose) addToTrajectory(report.stamp_ns, report.pose.position);
  if (!live.pending) {  // at most ten renders a second, however fast the stream
    live.pending = true;
    setTimeout(render, 100);
  }
}

// Points of the planar covariance ellipse (95 %) of a pose whose covariance is in the body frame.
function ellipsePoints(pose) {
  const c = pose.covariance, yaw = pose.yaw_rad, [x, y] = pose.position;
  const a = c[0], b = c[1], d = c[7];  // body xx, xy, yy
  const mean = (a + d) / 2, diff = Math.sqrt(((a - d) / 2) ** 2 + b * b);
  const r1 = Math.sqrt(CHI2_95_2D * Math.max(mean + diff, 0));
  const r2 = Math.sqrt(CHI2_95_2D * Math.max(mean - diff, 0));
  const angle = yaw + 0.5 * Math.atan2(2 * b, a - d);
  const pts = [];
  for (let i = 0; i < 48; ++i) {
    const t = (2 * Math.PI * i) / 48, u = r1 * Math.cos(t), v = r2 * Math.sin(t);
    pts.push(xy([x + u * Math.cos(angle) - v * Math.sin(angle),
                 y + u * Math.sin(angle) + v * Math.cos(angle)]));
  }
  return pts;
}

// A triangle along the heading: a car's length, or 28 pixels when zoomed out.
function headingPoints(pose) {
  const [x, y] = pose.position, c = Math.cos(pose.yaw_rad), s = Math.sin(pose.yaw_rad);
  const len = Math.max(4.5, 28 / Math.pow(2, map.getZoom())), half = len / 3;
  const at = (f, l) => xy([x + f * c - l * s, y + f * s + l * c]);
  return [at(len, 0), at(-half / 2, half), at(-half / 2, -half)];
}

const fmt = (v, digits) => (v === undefined || v === null) ? '–' : Number(v).toFixed(digits);

function statsText(entries) {
  return entries.map(([k, v]) =>
      `${k} ${typeof v === 'number' && !Number.isInteger(v) ? v.toPrecision(3) : v}`).join(', ');
}

// One card per plugin: its newest verdict, the reason, the score and inlier numbers, and every
// other number of its stats folded away.
function renderModalities(newest) {
  const list = $('modalities');
  list.replaceChildren();
  for (const name of Object.keys(live.modalities).sort()) {
    const m = live.modalities[name];
    const card = document.createElement('div');
    card.dataset.plugin = name;
    card.dataset.accepted = m.accepted;
    card.className = 'modality ' + (m.accepted ? 'accepted' : 'rejected') +
                     (m.stamp_ns === newest ? ' newest' : '');
    const age = (newest - m.stamp_ns) / 1e9;
    card.innerHTML = '<div class="head"><b class="name"></b> <span class="verdict"></span>' +
                     '<span class="ms"></span></div><div class="reason"></div>' +
                     '<div class="key-stats"></div><details><summary>all stats</summary>' +
                     '<div class="all-stats"></div></details>';
    card.querySelector('.name').textContent = name;
    card.querySelector('.verdict').textContent = (m.accepted ? 'accepted' : 'rejected') +
                                                 (age > 0 ? ` · ${age.toFixed(1)} s ago` : '');
    card.querySelector('.ms').textContent = fmt(m.milliseconds, 2) + ' ms';
    card.querySelector('.reason').textContent = m.reason;
    const entries = Object.entries(m.stats || {});
    card.querySelector('.key-stats').textContent =
        statsText(entries.filter(([k]) => /score|inlier|match/.test(k)));
    card.querySelector('.all-stats').textContent = statsText(entries);
    list.appendChild(card);
  }
}

function render() {
  live.pending = false;
  const {sequence, report} = live.latest;
  $('state').textContent = report.state;
  $('state').className = 'badge state-' + report.state;
  $('sequence').textContent = sequence;
  $('frame-type').textContent = report.type + (report.localized ? ', localized' : '');
  $('stamp').textContent = (report.stamp_ns / 1e9).toFixed(3) + ' s';
  $('graph').textContent = `${report.graph.nodes} nodes, solve ${fmt(report.graph.solve_ms, 2)} ms` +
                           ` · frame ${fmt(report.total_ms, 2)} ms`;
  $('event').textContent = report.event || '–';
  document.body.dataset.sequence = sequence;
  renderModalities(report.stamp_ns);
  if (!report.has_pose) return;
  const pose = report.pose, c = pose.covariance;
  $('position').textContent = `x ${fmt(pose.position[0], 2)} m, y ${fmt(pose.position[1], 2)} m`;
  $('heading').textContent = `${fmt((pose.yaw_rad * 180) / Math.PI, 1)}° ± ` +
                             `${fmt((Math.sqrt(c[35]) * 180) / Math.PI, 2)}°`;
  $('sigma').textContent = `${fmt(Math.sqrt(c[0]), 3)} m / ${fmt(Math.sqrt(c[7]), 3)} m`;
  const at = xy(pose.position);
  if (!live.marker) {
    live.marker = L.circleMarker(at, {renderer: svg, className: 'pose-marker', radius: 6,
                                      color: '#ffffff', weight: 2, fillColor: '#d7263d',
                                      fillOpacity: 1, interactive: false});
    live.pose.addLayer(live.ellipse).addLayer(live.heading).addLayer(live.marker);
  }
  live.marker.setLatLng(at);
  live.ellipse.setLatLngs(ellipsePoints(pose));
  live.heading.setLatLngs(headingPoints(pose));
  if (!live.centred) {
    live.centred = true;
    map.setView(at, 2);
  } else if ($('follow').checked && !map.getBounds().pad(-0.25).contains(at)) {
    map.panTo(at, {animate: false});
  }
}

async function startLive(info) {
  if (!info.live) return false;  // mozard-map view: the map only
  $('live').hidden = false;
  // The pose first, then the trajectory (which holds it), then the stream after it.
  const pose = await getJson('/v1/pose');
  for (const p of (await getJson('/v1/trajectory')).poses) addToTrajectory(p.stamp_ns, p.position);
  addOverlay(L.layerGroup([live.trajectory]), 'trajectory', '#1f6feb');
  addOverlay(live.pose, 'pose (95 % ellipse)', '#d7263d');
  if (pose.report) onReport(pose.sequence, pose.report);
  const stream = new EventSource('/v1/pose/stream?after=' + pose.sequence);
  stream.addEventListener('pose', (e) => onReport(Number(e.lastEventId), JSON.parse(e.data)));
  stream.onopen = () => setConnection('live', 'live');
  stream.onerror = () => setConnection('reconnecting', 'lost');
  map.on('dragstart', () => { $('follow').checked = false; });
  map.on('zoomend', () => { if (live.latest) render(); });
  return true;
}

function setConnection(text, cls) {
  $('connection').textContent = text;
  $('connection').className = 'badge connection-' + cls;
}

async function main() {
  try {
    const isLive = await startLive(await loadMap());
    document.body.dataset.mode = isLive ? 'live' : 'map';
    $('sessions').hidden = isLive;
    if (!isLive) setConnection('map only', 'map');
    await refreshLayers();
  } catch (err) {
    showError(err.message);
    setConnection('error', 'lost');
  }
}

main();
