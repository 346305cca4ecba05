#include "report.h"

#include "mozard/core/console_log.h"
#include "svg.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

namespace mozard::demo {
namespace {

const char* kColorBoth = "#1a9850", *kColorCurb = "#f28e2b", *kColorVisual = "#4e79a7", *kColorNone = "#d62728";

// The colour of each frame of `t` by what localized the drive there: a modality counts from an
// accepted frame of it for the recall's hold (0.15 s), so curb and camera frames, which take
// turns, give "both" when both modalities are accepted.
std::vector<const char*> ModalityColors(const RunTrace& t) {
  const Duration hold = Duration::FromSeconds(eval::EvalOptions().max_frame_hold_s);
  std::vector<const char*> colors;
  std::optional<Stamp> curb, visual;  // the newest accepted frame of each
  for (const auto& f : t.frames) {
    if (f.curb) curb = f.stamp;
    if (f.visual) visual = f.stamp;
    const bool c = curb && f.stamp - *curb <= hold, v = visual && f.stamp - *visual <= hold;
    colors.push_back(!f.localized && !c && !v ? kColorNone : c && v ? kColorBoth : c ? kColorCurb : v ? kColorVisual : kColorNone);
  }
  return colors;
}

// Writes `svg` to out_dir/name and keeps its text for the HTML report.
bool SavePlot(const Svg& svg, const std::string& out_dir, const std::string& name, const std::string& title,
              std::vector<HtmlPlot>* plots, std::string* error) {
  std::ofstream f(out_dir + "/" + name);
  f << svg.Document();
  if (!f) {
    if (error) *error = out_dir + "/" + name + ": cannot write";
    return false;
  }
  plots->push_back({title, svg.Document()});
  return true;
}

Svg TrajectoryPlot(const sim::City& city, const RunTrace& trace) {
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& p : trace.reference) {
    x0 = std::min(x0, p.pose.translation().x()), x1 = std::max(x1, p.pose.translation().x());
    y0 = std::min(y0, p.pose.translation().y()), y1 = std::max(y1, p.pose.translation().y());
  }
  x0 -= 30, x1 += 30, y0 -= 30, y1 += 30;
  // The canvas takes the drive's shape: 1100 px wide, as high as the extent needs at equal scale.
  const int width = 1100, margin = 60, top = 64;
  const double aspect = (y1 - y0) / std::max(1.0, x1 - x0);
  // (At least 220 px: a long straight drive is a strip; more would only add blank rows.)
  const int height = std::clamp(static_cast<int>(top + margin + (width - 2 * margin) * aspect), 220, 1500);
  Svg svg(width, height, x0, x1, y0, y1, true, margin, top);
  for (const auto& b : city.world.buildings) {
    std::vector<std::pair<double, double>> pts;
    for (const auto& c : b.footprint) pts.push_back({c.x(), c.y()});
    pts.push_back(pts.front());
    svg.Polyline(pts, "#bbbbbb", 1.0);
  }
  for (const auto& c : city.world.curbs) {
    if (!c.ExistsIn(trace.session)) continue;
    std::vector<std::pair<double, double>> pts;
    for (const auto& p : c.points) pts.push_back({p.x(), p.y()});
    svg.Polyline(pts, "#555555", 0.8);
  }
  const std::vector<const char*> colors = ModalityColors(trace);
  for (std::size_t i = 0; i < trace.frames.size(); ++i) {
    const auto& f = trace.frames[i];
    svg.Dot(f.x, f.y, f.localized ? 1.6 : 2.4, colors[i]);
  }
  // Legend and scale in the band above the plot area, never over the data.
  svg.Mask();
  svg.Axes("east [m]", "north [m]", x0, x1, y0, y1);
  svg.Text(margin, 22, trace.system + " on s" + std::to_string(trace.session) + " against the map (s1), each frame coloured by what localized it:");
  double lx = margin;
  for (const auto& [label, color] : std::vector<std::pair<std::string, const char*>>{
           {"both modalities", kColorBoth}, {"curbs only", kColorCurb}, {"visual only", kColorVisual},
           {"not localized", kColorNone}}) {
    svg.Text(lx, 44, "\u25CF " + label, "start", color);
    lx += 24 + 7.0 * static_cast<double>(label.size());
  }
  svg.Text(lx + 10, 44, "grey: curbs (thin) and buildings of the world");
  const double bar = NiceStep(x1 - x0, 5);
  svg.ScaleBar(bar, width - margin, 44, Fmt("%g m", bar));
  return svg;
}

// Distance travelled at each reference pose (jumps of 5 m or more between routes left out).
std::vector<double> ReferenceDistances(const RunTrace& t) {
  std::vector<double> dist(t.reference.size(), 0.0);
  for (size_t i = 1; i < t.reference.size(); ++i) {
    const double step = (t.reference[i].pose.translation() - t.reference[i - 1].pose.translation()).head<2>().norm();
    dist[i] = dist[i - 1] + (step < 5.0 ? step : 0.0);
  }
  return dist;
}

// Planar error of each estimated pose against the reference pose nearest in time, over distance.
std::vector<std::pair<double, double>> ErrorOverDistance(const RunTrace& t) {
  const std::vector<double> dist = ReferenceDistances(t);
  std::vector<std::pair<double, double>> out;
  size_t j = 0;
  for (const auto& e : t.estimate) {
    while (j + 1 < t.reference.size() && t.reference[j + 1].stamp <= e.stamp) ++j;
    size_t k = j;
    if (j + 1 < t.reference.size() && (t.reference[j + 1].stamp - e.stamp).ns < (e.stamp - t.reference[j].stamp).ns) k = j + 1;
    if (std::abs((t.reference[k].stamp - e.stamp).ToSeconds()) > 0.02) continue;
    out.push_back({dist[k], (e.pose.translation() - t.reference[k].pose.translation()).head<2>().norm()});
  }
  return out;
}

Svg ErrorPlot(const std::vector<const RunTrace*>& traces) {
  double xmax = 1, ymax = 0.5;
  std::vector<std::vector<std::pair<double, double>>> series;
  for (const auto* t : traces) {
    series.push_back(ErrorOverDistance(*t));
    for (const auto& [d, e] : series.back()) xmax = std::max(xmax, d);
  }
  // The y range: the 99th percentile of the errors rounded up to a round step (at least 0.1 m, at
  // most 1 m), so that centimetre errors do not lie flat on the axis; larger ones are clipped.
  std::vector<double> all;
  for (const auto& sr : series)
    for (const auto& [d, e] : sr) all.push_back(e);
  const double p99 = eval::Percentile(all, 99);
  const double step = NiceStep(std::clamp(p99, 0.1, 1.0), 4);
  ymax = std::clamp(std::ceil(p99 / step - 1e-9) * step, 0.1, 1.0);
  // Above the plot: per run a strip of what localized each stretch (the modality colours of the
  // trajectory plot); the error lines take colours of their own.
  const int strip = 14, top = 44 + strip * static_cast<int>(traces.size()), margin = 80;
  Svg svg(1000, 400 + top, 0, xmax, 0, ymax, false, margin, top);
  svg.Axes("distance travelled [m]", Fmt("planar error [m] (clipped at %g m)", ymax), 0, xmax, 0, ymax);
  const char* colors[] = {"#222222", "#9467bd", "#8c564b", "#17becf"};
  // The first run (MOZARD) drawn last, on top of the others.
  for (size_t i = series.size(); i-- > 0;) {
    std::vector<std::pair<double, double>> clipped;
    for (const auto& [d, e] : series[i]) clipped.push_back({d, std::min(e, ymax)});
    svg.Polyline(clipped, colors[i % 4], 1.0, 0.8);
  }
  for (size_t i = 0; i < series.size(); ++i) {
    const std::string label = traces[i]->system + " s" + std::to_string(traces[i]->session);
    svg.Text(margin + 170.0 * i, 18, "\u2014 error of " + label, "start", colors[i % 4]);
    // The strip: runs of frames with one colour, from the distance of the first to the next.
    const RunTrace& t = *traces[i];
    const std::vector<double> dist = ReferenceDistances(t);
    const double y = 30 + strip * static_cast<double>(i);
    svg.Text(margin - 6, y + 9, label, "end");
    std::size_t j = 0;
    double from = -1;
    const char* color = nullptr;
    auto flush = [&](double to) {
      if (color && to > from)
        svg.PixelRect(svg.X(from), y, std::max(0.5, svg.X(to) - svg.X(from)), strip - 4, color);
    };
    const std::vector<const char*> frame_colors = ModalityColors(t);
    for (std::size_t k = 0; k < t.frames.size(); ++k) {
      while (j + 1 < t.reference.size() && t.reference[j + 1].stamp <= t.frames[k].stamp) ++j;
      if (dist.empty()) break;
      const char* c = frame_colors[k];
      if (c == color) continue;
      flush(dist[j]);
      from = dist[j], color = c;
    }
    if (!dist.empty()) flush(dist.back());
  }
  double lx = margin + 170.0 * static_cast<double>(series.size()) + 20;
  for (const auto& [label, color] : std::vector<std::pair<std::string, const char*>>{
           {"both", kColorBoth}, {"curbs", kColorCurb}, {"visual", kColorVisual}, {"none", kColorNone}}) {
    svg.Text(lx, 18, "\u25A0 " + label, "start", color);
    lx += 30 + 7.0 * static_cast<double>(label.size());
  }
  return svg;
}

// Table I as a chart: one group per map and session, MOZARD's bar beside VIZARD's, the recall
// written on each bar.
Svg RecallPlot(const DemoResult& r) {
  std::vector<std::pair<int, int>> groups;  // (map sessions, session) in the runs' order
  for (const auto& run : r.runs)
    if (std::find(groups.begin(), groups.end(), std::make_pair(run.map_sessions, run.session)) == groups.end())
      groups.push_back({run.map_sessions, run.session});
  const int n = std::max(1, static_cast<int>(groups.size()));
  double ymin = 100;
  for (const auto& run : r.runs) ymin = std::min(ymin, 100 * run.eval.recall);
  ymin = std::max(0.0, std::floor(ymin / 5) * 5 - 5);
  Svg svg(std::max(560, 120 + 110 * n), 440, 0, n, ymin, 100, false, 60, 50);
  svg.Axes("", "recall [%]", 0, n, ymin, 100, /*x_ticks=*/false);
  for (int g = 0; g < static_cast<int>(groups.size()); ++g) {
    for (const auto& run : r.runs) {
      if (run.map_sessions != groups[g].first || run.session != groups[g].second) continue;
      if (run.system != "MOZARD" && run.system != "VIZARD") continue;  // the LiDAR system: in the tables
      const bool mozard = run.system == "MOZARD";
      const double x = g + (mozard ? 0.1 : 0.5), value = 100 * run.eval.recall;
      svg.Rect(x, ymin, 0.4, value - ymin, mozard ? kColorBoth : kColorVisual);
      svg.Text(svg.X(x + 0.2), svg.Y(value) - 4, Fmt("%.1f", value), "middle");
      if (!mozard) continue;
      svg.Text(svg.X(g + 0.5), svg.Y(ymin) + 16, "map " + run.map_label, "middle");
      svg.Text(svg.X(g + 0.5), svg.Y(ymin) + 30,
               run.session_name + (run.route == "standard" ? "" : " " + run.route), "middle");
    }
  }
  svg.Text(60, 22, "Recall per run", "start");
  svg.Text(170, 22, "\u25A0 MOZARD (visual + curbs)", "start", kColorBoth);
  svg.Text(360, 22, "\u25A0 VIZARD (visual only)", "start", kColorVisual);
  return svg;
}

// Runtime per module over all runs of `system`: calls-weighted mean, p99 = the worst run's p99.
std::map<std::string, ModuleTiming> AggregateTimings(const std::vector<RunResult>& runs, const std::string& system) {
  std::map<std::string, ModuleTiming> agg;
  for (const auto& r : runs) {
    if (r.system != system) continue;
    for (const auto& t : r.timings) {
      auto& a = agg[t.module];
      a.module = t.module;
      a.mean_ms = (a.mean_ms * a.calls + t.mean_ms * t.calls) / std::max<std::int64_t>(1, a.calls + t.calls);
      a.calls += t.calls;
      a.p99_ms = std::max(a.p99_ms, t.p99_ms);
    }
  }
  return agg;
}

// Planar distance travelled along a reference at a stamp (linear between its poses); steps over
// a second (gaps between routes) are not travel, as in the evaluation.
class Travel {
 public:
  explicit Travel(const std::vector<session::StampedPose>& reference) : reference_(reference) {
    distance_.assign(reference.size(), 0.0);
    for (std::size_t i = 1; i < reference.size(); ++i) {
      const bool gap = (reference[i].stamp - reference[i - 1].stamp).ToSeconds() > 1.0;
      const double step =
          (reference[i].pose.translation() - reference[i - 1].pose.translation()).head<2>().norm();
      distance_[i] = distance_[i - 1] + (gap ? 0.0 : step);
    }
  }
  double At(Stamp t) const {
    if (reference_.empty()) return 0.0;
    if (t <= reference_.front().stamp) return 0.0;
    if (t >= reference_.back().stamp) return distance_.back();
    const auto it = std::upper_bound(reference_.begin(), reference_.end(), t,
                                     [](Stamp a, const session::StampedPose& p) { return a < p.stamp; });
    const std::size_t i = static_cast<std::size_t>(it - reference_.begin());  // reference_[i - 1] <= t < [i]
    const double span = (reference_[i].stamp - reference_[i - 1].stamp).ToSeconds();
    const double f = span > 0 ? (t - reference_[i - 1].stamp).ToSeconds() / span : 0.0;
    return distance_[i - 1] + f * (distance_[i] - distance_[i - 1]);
  }

 private:
  const std::vector<session::StampedPose>& reference_;
  std::vector<double> distance_;
};

template <typename Count>
std::string MostFrequent(const std::map<std::string, Count>& counts, Count* count) {
  std::string best;
  *count = 0;
  for (const auto& [key, n] : counts)
    if (n > *count) best = key, *count = n;
  return best;
}

// ---- report.html --------------------------------------------------------------------------

const char* kCss = R"(body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:0.5em 0 1em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right;vertical-align:top}
th{background:#f3f3f3}td.text,th.text{text-align:left}
td span{display:block;white-space:nowrap}.mozard{color:#1a9850;font-weight:600}.vizard{color:#4e79a7}
.none{color:#999}figure{margin:1em 0}figcaption{font-weight:600;margin-bottom:0.3em}
svg{max-width:100%;height:auto;border:1px solid #eee}.note{color:#555;font-size:0.9em})";

std::string H(const std::string& text) { return EscapeXml(text); }

std::string SessionHeader(const DemoResult& r, int session) {
  for (const auto& run : r.runs)
    if (run.session == session)
      return run.session_name + (run.route == "standard" ? "" : " (" + run.route + ")");
  return "s" + std::to_string(session);
}

// One table in the paper's layout: a row per map, a column per session, in each cell the
// MOZARD and the VIZARD figure (`cell` of the run), "-" where the map does not meet the session.
template <typename Cell>
std::string LayoutTable(const DemoResult& r, const std::string& id, const std::string& corner, Cell cell) {
  std::set<int> session_set, map_set;
  for (const auto& run : r.runs) session_set.insert(run.session), map_set.insert(run.map_sessions);
  auto find = [&](const std::string& system, int map, int session) -> const RunResult* {
    for (const auto& run : r.runs)
      if (run.system == system && run.map_sessions == map && run.session == session) return &run;
    return nullptr;
  };
  std::ostringstream h;
  h << "<table id=\"" << H(id) << "\">\n<thead><tr><th class=\"text\">" << H(corner) << "</th>";
  for (int k : session_set) h << "<th>" << H(SessionHeader(r, k)) << "</th>";
  h << "</tr></thead>\n<tbody>\n";
  for (int m : map_set) {
    h << "<tr><th class=\"text\">" << H(MapLabel(m)) << "</th>";
    for (int k : session_set) {
      const RunResult* mozard = find("MOZARD", m, k);
      const RunResult* vizard = find("VIZARD", m, k);
      if (!mozard && !vizard) {
        h << "<td class=\"none\">-</td>";
        continue;
      }
      h << "<td data-map=\"" << H(MapLabel(m)) << "\" data-session=\"" << H((mozard ? mozard : vizard)->session_name)
        << "\">";
      h << "<span class=\"mozard\">MOZARD " << H(mozard ? cell(*mozard) : "-") << "</span>";
      h << "<span class=\"vizard\">VIZARD " << H(vizard ? cell(*vizard) : "-") << "</span></td>";
    }
    h << "</tr>\n";
  }
  h << "</tbody></table>\n";
  return h.str();
}

std::string ModalityTable(const DemoResult& r) {
  std::ostringstream h;
  h << "<table id=\"modality\">\n<thead><tr><th class=\"text\">map</th><th class=\"text\">session</th>"
       "<th>MOZARD recall</th><th>curbs</th><th>visual</th><th>VIZARD recall</th></tr></thead>\n<tbody>\n";
  for (const auto& run : r.runs) {
    if (run.system != "MOZARD") continue;
    std::string viz = "-";
    for (const auto& v : r.runs)
      if (v.system == "VIZARD" && v.map_sessions == run.map_sessions && v.session == run.session)
        viz = Fmt("%.2f %%", 100 * v.eval.recall);
    h << "<tr><td class=\"text\">" << H(run.map_label) << "</td><td class=\"text\">"
      << H(run.session_name + (run.route == "standard" ? "" : " (" + run.route + ")")) << "</td><td>"
      << H(Fmt("%.2f %%", 100 * run.eval.recall)) << "</td><td>" << H(Fmt("%.2f %%", 100 * run.curb_recall))
      << "</td><td>" << H(Fmt("%.2f %%", 100 * run.visual_recall)) << "</td><td>" << H(viz) << "</td></tr>\n";
  }
  h << "</tbody></table>\n";
  return h.str();
}

// Every run of every system (the LiDAR mixes too), grouped by map and session: recall and the
// along-track error over the drive and on the stretches without facades.
std::string AlongTable(const DemoResult& r) {
  std::vector<const RunResult*> runs;
  for (const auto& run : r.runs) runs.push_back(&run);
  std::stable_sort(runs.begin(), runs.end(), [](const RunResult* a, const RunResult* b) {
    return std::make_pair(a->map_sessions, a->session) < std::make_pair(b->map_sessions, b->session);
  });
  std::ostringstream h;
  h << "<table id=\"along\">\n<thead><tr><th class=\"text\">map</th><th class=\"text\">session</th>"
       "<th class=\"text\">system</th><th>recall</th><th>along-track median [p90] [m]</th>"
       "<th>without facades: recall</th><th>without facades: along-track median [p90] [m]</th></tr></thead>\n"
       "<tbody>\n";
  for (const RunResult* run : runs) {
    const bool open = run->open_eval.reference_poses > 0;
    h << "<tr><td class=\"text\">" << H(run->map_label) << "</td><td class=\"text\">"
      << H(run->session_name + (run->route == "standard" ? "" : " (" + run->route + ")")) << "</td><td class=\"text\">"
      << H(run->system) << "</td><td>" << H(Fmt("%.2f %%", 100 * run->eval.recall)) << "</td><td>"
      << H(Fmt2("%.3f [%.3f]", run->eval.along_m.median, run->eval.along_m.p90)) << "</td><td>"
      << (open ? H(Fmt("%.2f %%", 100 * run->open_eval.recall)) : std::string("-")) << "</td><td>"
      << (open ? H(Fmt2("%.3f [%.3f]", run->open_eval.along_m.median, run->open_eval.along_m.p90)) : std::string("-"))
      << "</td></tr>\n";
  }
  h << "</tbody></table>\n";
  return h.str();
}

std::string RuntimeTable(const DemoResult& r) {
  const auto mozard = AggregateTimings(r.runs, "MOZARD"), vizard = AggregateTimings(r.runs, "VIZARD");
  std::set<std::string> modules;
  for (const auto& [name, t] : mozard) modules.insert(name);
  for (const auto& [name, t] : vizard) modules.insert(name);
  std::ostringstream h;
  h << "<table id=\"runtime\">\n<thead><tr><th class=\"text\">module</th><th>MOZARD mean</th><th>MOZARD p99</th>"
       "<th>MOZARD calls</th><th>VIZARD mean</th><th>VIZARD p99</th><th>VIZARD calls</th></tr></thead>\n<tbody>\n";
  auto cells = [&](const std::map<std::string, ModuleTiming>& agg, const std::string& name) {
    const auto it = agg.find(name);
    if (it == agg.end()) return std::string("<td>-</td><td>-</td><td>-</td>");
    return "<td>" + H(Fmt("%.2f", it->second.mean_ms)) + "</td><td>" + H(Fmt("%.2f", it->second.p99_ms)) +
           "</td><td>" + std::to_string(it->second.calls) + "</td>";
  };
  for (const auto& name : modules)
    h << "<tr><td class=\"text\">" << H(name) << "</td>" << cells(mozard, name) << cells(vizard, name) << "</tr>\n";
  h << "</tbody></table>\n";
  return h.str();
}

// Per run: the stretches without localization, the longest kMaxStretchesShown in drive order.
constexpr std::size_t kMaxStretchesShown = 12;

std::string LostTable(const DemoResult& r) {
  std::ostringstream h;
  h << "<table id=\"lost-summary\">\n<thead><tr><th class=\"text\">system</th><th class=\"text\">map</th>"
       "<th class=\"text\">session</th><th>stretches</th><th>not localized [m]</th><th>longest [m]</th>"
       "<th class=\"text\">cause of most of the lost distance</th></tr></thead>\n<tbody>\n";
  for (const auto& run : r.runs) {
    double total = 0, longest = 0;
    std::map<std::string, double> by_cause;
    for (const auto& l : run.lost) {
      total += l.length_m, longest = std::max(longest, l.length_m);
      by_cause[l.cause.empty() ? "(no reason given)" : l.cause] += l.length_m;
    }
    double cause_m = 0;
    const std::string cause = MostFrequent(by_cause, &cause_m);
    h << "<tr><td class=\"text\">" << H(run.system) << "</td><td class=\"text\">" << H(run.map_label)
      << "</td><td class=\"text\">" << H(run.session_name) << "</td><td>" << run.lost.size() << "</td><td>"
      << H(Fmt("%.1f", total)) << "</td><td>" << H(Fmt("%.1f", longest)) << "</td><td class=\"text\">"
      << (cause.empty() ? "-" : H(cause) + " " + H(Fmt("(%.0f m)", cause_m))) << "</td></tr>\n";
  }
  h << "</tbody></table>\n";
  h << "<table id=\"lost\">\n<thead><tr><th class=\"text\">run</th><th>from [m]</th><th>length [m]</th>"
       "<th>duration [s]</th><th>frames</th><th class=\"text\">state</th><th class=\"text\">most frequent "
       "reason of its frames</th><th>frames with it</th></tr></thead>\n<tbody>\n";
  for (const auto& run : r.runs) {
    std::vector<const LostStretch*> shown;
    for (const auto& l : run.lost) shown.push_back(&l);
    std::stable_sort(shown.begin(), shown.end(),
                     [](const LostStretch* a, const LostStretch* b) { return a->length_m > b->length_m; });
    const std::size_t hidden = shown.size() > kMaxStretchesShown ? shown.size() - kMaxStretchesShown : 0;
    shown.resize(std::min(shown.size(), kMaxStretchesShown));
    std::sort(shown.begin(), shown.end(),
              [](const LostStretch* a, const LostStretch* b) { return a->start_m < b->start_m; });
    const std::string label = run.system + " " + run.map_label + " on " + run.session_name;
    for (const auto* l : shown) {
      h << "<tr><td class=\"text\">" << H(label) << "</td><td>" << H(Fmt("%.1f", l->start_m)) << "</td><td>"
        << H(Fmt("%.1f", l->length_m)) << "</td><td>" << H(Fmt("%.1f", l->duration_s)) << "</td><td>" << l->frames
        << "</td><td class=\"text\">" << H(l->state) << "</td><td class=\"text\" title=\"" << H(l->cause_example)
        << "\">" << H(l->cause.empty() ? "-" : l->cause) << "</td><td>" << l->cause_frames << "</td></tr>\n";
    }
    if (hidden > 0)
      h << "<tr><td class=\"text\">" << H(label) << "</td><td class=\"text\" colspan=\"7\">and " << hidden
        << " shorter stretches (all in report.json)</td></tr>\n";
  }
  h << "</tbody></table>\n";
  return h.str();
}

}  // namespace

std::vector<LostStretch> FindLostStretches(const std::vector<FrameOutcome>& frames,
                                           const std::vector<session::StampedPose>& reference,
                                           double hold_s, double min_length_m) {
  std::vector<LostStretch> out;
  if (reference.size() < 2) return out;
  const Travel travel(reference);
  const Duration hold = Duration::FromSeconds(hold_s);
  const Stamp drive_start = reference.front().stamp;
  // The frames strictly between two localized frames (or the drive's ends) are the failed ones;
  // the travel from the first one's hold to the next localized frame is not localized.
  auto emit = [&](Stamp begin, Stamp end, std::size_t first, std::size_t last) {
    if (!(begin < end)) return;
    LostStretch l;
    l.start_m = travel.At(begin);
    l.length_m = travel.At(end) - l.start_m;
    if (l.length_m < min_length_m) return;
    l.start_s = (begin - drive_start).ToSeconds();
    l.duration_s = (end - begin).ToSeconds();
    std::map<std::string, std::int64_t> states, causes;
    std::map<std::string, std::string> examples;
    for (std::size_t i = first; i < last; ++i) {
      ++l.frames;
      ++states[frames[i].state];
      std::set<std::string> kinds;  // a frame counts once per kind
      for (const auto& reason : frames[i].reasons) {
        const std::string kind = cli::MessageKind(reason);
        if (!kinds.insert(kind).second) continue;
        ++causes[kind];
        examples.emplace(kind, reason);
      }
    }
    std::int64_t n = 0;
    l.state = MostFrequent(states, &n);
    l.cause = MostFrequent(causes, &l.cause_frames);
    if (!l.cause.empty()) l.cause_example = examples[l.cause];
    out.push_back(std::move(l));
  };
  std::size_t previous = frames.size();  // the last localized frame, none yet
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (!frames[i].localized) continue;
    const Stamp begin = previous < frames.size() ? frames[previous].stamp + hold : drive_start;
    emit(begin, std::min(frames[i].stamp, reference.back().stamp), previous < frames.size() ? previous + 1 : 0, i);
    previous = i;
  }
  const Stamp begin = previous < frames.size() ? frames[previous].stamp + hold : drive_start;
  emit(std::max(begin, drive_start), reference.back().stamp, previous < frames.size() ? previous + 1 : 0,
       frames.size());
  return out;
}

std::string HtmlReport(const DemoResult& result, const std::vector<HtmlPlot>& plots) {
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
       "<title>MOZARD demo: Table I on the synthetic city</title>\n<style>\n"
    << kCss << "\n</style>\n</head>\n<body>\n";
  h << "<h1>MOZARD demo: the multi-session experiment (Table I) on the synthetic city</h1>\n";
  h << "<p>Each map is evaluated against every later session; then the next session, localized by MOZARD, "
       "joins the map. Errors are against the session's RTK reference. Recall is the share of the travelled "
       "distance with a successful localization (visual: at least 10 inliers after optimization; MOZARD also: "
       "an accepted curb alignment). MOZARD = visual keypoints + curbstones + odometry, VIZARD = visual "
       "keypoints + odometry.</p>\n";
  h << "<p class=\"note\">Time: simulation " << H(Fmt("%.1f s", result.sim_s)) << ", mapping "
    << H(Fmt("%.1f s", result.mapping_s)) << ", localization " << H(Fmt("%.1f s", result.localization_s))
    << ", total " << H(Fmt("%.1f s", result.total_s)) << ".</p>\n";
  h << "<h2>Table I: recall [%]</h2>\n"
    << LayoutTable(result, "table1-recall", "map \\ session",
                   [](const RunResult& r) { return Fmt("%.2f", 100 * r.eval.recall); });
  // Planar and lateral in tables of their own: in one cell they made the table wider than the
  // page (seen in Chromium).
  h << "<h2>Table I: planar error median [p90] [m]</h2>\n"
    << LayoutTable(result, "table1-planar", "map \\ session", [](const RunResult& r) {
         return Fmt2("%.3f [%.3f]", r.eval.planar_m.median, r.eval.planar_m.p90);
       });
  h << "<h2>Table I: lateral error median [p90] [m]</h2>\n"
    << LayoutTable(result, "table1-lateral", "map \\ session", [](const RunResult& r) {
         return Fmt2("%.3f [%.3f]", r.eval.lateral_m.median, r.eval.lateral_m.p90);
       });
  h << "<h2>Table I: orientation median [p90] [deg]</h2>\n"
    << LayoutTable(result, "table1-orientation", "map \\ session", [](const RunResult& r) {
         return Fmt2("%.2f [%.2f]", r.eval.orientation_deg.median, r.eval.orientation_deg.p90);
       });
  h << "<h2>Recall by modality</h2>\n<p class=\"note\">MOZARD runs: the share of the distance each modality "
       "localized (alone or with the other).</p>\n"
    << ModalityTable(result);
  h << "<h2>Along-track error per system and mix of modalities</h2>\n<p class=\"note\">Every run, the LiDAR "
       "mixes (MOZARD+poles, ...) too: recall and the along-track error (|x| of the error in the reference's "
       "body frame) over the drive and on the stretches without facades (trunk zones park, field, bare), "
       "where the curbs of a straight road say nothing along it.</p>\n"
    << AlongTable(result);
  h << "<h2>Runtime per call [ms]</h2>\n<p class=\"note\">Calls-weighted mean over all runs of a system; p99 = "
       "the worst run's p99. A plugin's <code>Process</code> per call; pose_graph: solve + covariance per "
       "frame; frame_total: the whole frame in the Localizer.</p>\n"
    << RuntimeTable(result);
  h << "<h2>What was lost where</h2>\n<p class=\"note\">Stretches of at least " << H(Fmt("%.0f m", kMinLostStretchM))
    << " of the drive that no localized frame covers (as the recall counts them), with the estimator's "
       "state and the most frequent reason its frames give (numbers and details left out; hover for one "
       "full reason). Distances along the reference drive.</p>\n"
    << LostTable(result);
  h << "<h2>Plots</h2>\n";
  for (const auto& plot : plots)
    h << "<figure>\n<figcaption>" << H(plot.title) << "</figcaption>\n" << plot.svg << "</figure>\n";
  h << "<p class=\"note\">Files beside this report: report.md, report.json, demo.log (the logs of the run), "
       "runs/map*/s*/ (each run's trajectory and frame reports), the plots as .svg.</p>\n";
  h << "</body>\n</html>\n";
  return h.str();
}

std::string DemoResult::Table() const {
  std::vector<std::string> systems;  // in the order of the runs: MOZARD, VIZARD, MOZARD+poles
  for (const auto& r : runs)
    if (std::find(systems.begin(), systems.end(), r.system) == systems.end()) systems.push_back(r.system);
  std::size_t name_width = 7;
  for (const auto& s : systems) name_width = std::max(name_width, s.size());
  std::set<int> session_set, map_set;
  for (const auto& r : runs) session_set.insert(r.session), map_set.insert(r.map_sessions);
  const std::vector<int> sessions(session_set.begin(), session_set.end());
  auto find = [&](const std::string& system, int map, int session) -> const RunResult* {
    for (const auto& r : runs)
      if (r.system == system && r.map_sessions == map && r.session == session) return &r;
    return nullptr;
  };
  auto block = [&](const std::string& title, int width, auto cell) {
    std::string s = title + "\n";
    char buf[64];
    s += std::string(name_width + 17, ' ');
    for (int k : sessions) {
      std::string label = "s" + std::to_string(k);
      for (const auto& r : runs) {
        if (r.session == k && r.route != "standard") {
          label += r.route == "reversed" ? " rev" : " turn";
          break;
        }
      }
      std::snprintf(buf, sizeof(buf), "%*s", width, label.c_str());
      s += buf;
    }
    s += "\n";
    for (const auto& system : systems) {
      for (int m : map_set) {
        const std::string name = m == *map_set.begin() ? system : "";
        std::snprintf(buf, sizeof(buf), "%-*s %-16s", static_cast<int>(name_width), name.c_str(), MapLabel(m).c_str());
        s += buf;
        for (int k : sessions) {
          const RunResult* r = find(system, m, k);
          const std::string c = r ? cell(*r) : "-";
          std::snprintf(buf, sizeof(buf), "%*s", width, c.c_str());
          s += buf;
        }
        s += "\n";
      }
    }
    return s + "\n";
  };
  std::string out;
  out += block("Recall [%]", 9, [](const RunResult& r) { return Fmt("%.2f", 100 * r.eval.recall); });
  out += block("Planar median [p90], lateral median [p90] [m]", 32, [](const RunResult& r) {
    return Fmt2("%.3f [%.3f], ", r.eval.planar_m.median, r.eval.planar_m.p90) +
           Fmt2("%.3f [%.3f]", r.eval.lateral_m.median, r.eval.lateral_m.p90);
  });
  out += block("Orientation median [p90] [deg]", 16, [](const RunResult& r) {
    return Fmt2("%.2f [%.2f]", r.eval.orientation_deg.median, r.eval.orientation_deg.p90);
  });
  out += block("Along-track median [p90] [m]", 16, [](const RunResult& r) {
    return Fmt2("%.3f [%.3f]", r.eval.along_m.median, r.eval.along_m.p90);
  });
  out += block("Without facades (park, field, bare): recall [%], along-track median [p90] [m]", 26,
               [](const RunResult& r) {
                 if (r.open_eval.reference_poses == 0) return std::string("-");
                 return Fmt("%.2f, ", 100 * r.open_eval.recall) +
                        Fmt2("%.3f [%.3f]", r.open_eval.along_m.median, r.open_eval.along_m.p90);
               });
  // Runtime per module, over all runs of each system.
  out += "Runtime per call [ms] (calls-weighted mean; p99 = worst run's p99)\n";
  for (const auto& system : systems) {
    for (const auto& [name, t] : AggregateTimings(runs, system)) {
      char buf[200];
      std::snprintf(buf, sizeof(buf), "  %-*s %-18s mean %7.2f  p99 %7.2f  (%lld calls)\n",
                    static_cast<int>(name_width), system.c_str(), name.c_str(), t.mean_ms, t.p99_ms,
                    static_cast<long long>(t.calls));
      out += buf;
    }
  }
  return out;
}

std::string DemoResult::ToJson() const {
  nlohmann::json j;
  j["timing_s"] = {{"simulation", sim_s}, {"mapping", mapping_s}, {"localization", localization_s}, {"total", total_s}};
  j["lidar_scans"] = lidar_scans;
  j["runs"] = nlohmann::json::array();
  for (const auto& r : runs) {
    nlohmann::json run;
    run["system"] = r.system;
    run["map"] = r.map_label;
    run["map_sessions"] = r.map_sessions;
    run["session"] = r.session_name;
    run["route"] = r.route;
    run["eval"] = nlohmann::json::parse(r.eval.ToJson());
    if (r.open_eval.reference_poses > 0) run["eval_without_facades"] = nlohmann::json::parse(r.open_eval.ToJson());
    run["curb_recall"] = r.curb_recall;
    run["visual_recall"] = r.visual_recall;
    run["replay_wall_s"] = r.replay_wall_s;
    run["frames_per_s"] = r.frames_per_s;
    for (const auto& t : r.timings)
      run["timings_ms"][t.module] = {{"calls", t.calls}, {"mean", t.mean_ms}, {"p50", t.p50_ms}, {"p99", t.p99_ms}};
    run["lost"] = nlohmann::json::array();
    for (const auto& l : r.lost)
      run["lost"].push_back({{"start_m", l.start_m}, {"length_m", l.length_m}, {"start_s", l.start_s},
                             {"duration_s", l.duration_s}, {"frames", l.frames}, {"state", l.state},
                             {"cause", l.cause}, {"cause_example", l.cause_example}, {"cause_frames", l.cause_frames}});
    j["runs"].push_back(run);
  }
  return j.dump(2);
}

bool WriteReport(const DemoResult& result, const sim::City& city, const std::vector<RunTrace>& traces,
                 const std::string& out_dir, std::string* error) {
  // Plots: trajectories and error of the last session on the base map, recall of every run.
  int last = 0;
  for (const auto& t : traces) last = std::max(last, t.session);
  std::vector<const RunTrace*> last_runs;
  for (const auto& t : traces)
    if (t.session == last) last_runs.push_back(&t);
  std::vector<std::string> images;
  std::vector<HtmlPlot> plots;
  for (const auto* t : last_runs) {
    const std::string name = "trajectory_" + t->system + "_s" + std::to_string(t->session) + ".svg";
    if (!SavePlot(TrajectoryPlot(city, *t), out_dir, name,
                  "Trajectory of " + t->system + " on s" + std::to_string(t->session) +
                      " against the map (s1), coloured by the modality that localized it",
                  &plots, error))
      return false;
    images.push_back(name);
  }
  if (!SavePlot(ErrorPlot(last_runs), out_dir, "error_over_distance.svg",
                "Planar error over the distance travelled, with what localized each stretch above it", &plots, error))
    return false;
  if (!SavePlot(RecallPlot(result), out_dir, "recall.svg", "Table I as a chart: recall per run, MOZARD beside VIZARD",
                &plots, error))
    return false;
  {
    std::ofstream html(out_dir + "/report.html");
    html << HtmlReport(result, plots);
    if (!html) {
      if (error) *error = out_dir + "/report.html: cannot write";
      return false;
    }
  }

  std::ofstream md(out_dir + "/report.md");
  md << "# MOZARD demo: the multi-session experiment (Table I) on the synthetic city\n\n";
  md << "The same in one page for a browser, with the stretches without localization and their causes: "
        "[report.html](report.html).\n\n";
  md << "Each map is evaluated against every later session; then the next session, localized by "
        "MOZARD, joins the map. Errors are against the session's RTK reference (ground_truth.tum). "
        "Recall is the fraction of travelled distance with a successful localization (visual: at "
        "least 10 inliers after optimization; MOZARD also: an accepted curb alignment).\n\n";
  md << "```\n" << result.Table() << "```\n\n";
  md << "Recall by modality (MOZARD runs: the share of distance each modality localized alone or together):\n\n";
  md << "| map | session | MOZARD recall | curbs | visual | VIZARD recall |\n|---|---|---|---|---|---|\n";
  for (const auto& r : result.runs) {
    if (r.system != "MOZARD") continue;
    double viz = 0;
    for (const auto& v : result.runs)
      if (v.system == "VIZARD" && v.map_sessions == r.map_sessions && v.session == r.session) viz = v.eval.recall;
    md << "| " << r.map_label << " | " << r.session_name
       << (r.route == "standard" ? "" : " (" + r.route + ")") << " | " << Fmt("%.2f %%", 100 * r.eval.recall) << " | "
       << Fmt("%.2f %%", 100 * r.curb_recall) << " | " << Fmt("%.2f %%", 100 * r.visual_recall) << " | "
       << Fmt("%.2f %%", 100 * viz) << " |\n";
  }
  md << "\nTime: simulation " << Fmt("%.1f s", result.sim_s)
     << (result.lidar_scans > 0 ? " (" + std::to_string(result.lidar_scans) + " LiDAR scans)" : std::string()) << ", mapping " << Fmt("%.1f s", result.mapping_s)
     << ", localization " << Fmt("%.1f s", result.localization_s) << ", total " << Fmt("%.1f s", result.total_s)
     << ".\n\n";
  md << "## Plots\n\n";
  for (const auto& img : images) md << "![" << img << "](" << img << ")\n\n";
  md << "![error over distance](error_over_distance.svg)\n\n![recall per run](recall.svg)\n";
  if (!md) {
    if (error) *error = out_dir + "/report.md: cannot write";
    return false;
  }
  return true;
}

}  // namespace mozard::demo
