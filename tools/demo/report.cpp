#include "report.h"

#include "svg.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

namespace mozard::demo {
namespace {

const char* kColorBoth = "#1a9850", *kColorCurb = "#f28e2b", *kColorVisual = "#4e79a7", *kColorNone = "#d62728";

bool TrajectoryPlot(const sim::City& city, const RunTrace& trace, const std::string& path, std::string* error) {
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& p : trace.reference) {
    x0 = std::min(x0, p.pose.translation().x()), x1 = std::max(x1, p.pose.translation().x());
    y0 = std::min(y0, p.pose.translation().y()), y1 = std::max(y1, p.pose.translation().y());
  }
  x0 -= 40, x1 += 40, y0 -= 40, y1 += 40;
  Svg svg(1100, 800, x0, x1, y0, y1, true, 30);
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
  for (const auto& f : trace.frames) {
    const char* color = f.curb && f.visual ? kColorBoth : f.curb ? kColorCurb : f.visual ? kColorVisual : kColorNone;
    svg.Dot(f.x, f.y, f.localized ? 1.6 : 2.4, color);
  }
  svg.Text(40, 20, trace.system + " on s" + std::to_string(trace.session) + " against the map (s1): ");
  svg.Text(40, 38, "both modalities", "start", kColorBoth);
  svg.Text(160, 38, "curbs only", "start", kColorCurb);
  svg.Text(250, 38, "visual only", "start", kColorVisual);
  svg.Text(350, 38, "not localized", "start", kColorNone);
  svg.Text(470, 38, "grey: curbs (thin) and buildings of the world");
  return svg.Save(path, error);
}

// Planar error of each estimated pose against the reference pose nearest in time, over distance.
std::vector<std::pair<double, double>> ErrorOverDistance(const RunTrace& t) {
  std::vector<double> dist(t.reference.size(), 0.0);
  for (size_t i = 1; i < t.reference.size(); ++i) {
    const double step = (t.reference[i].pose.translation() - t.reference[i - 1].pose.translation()).head<2>().norm();
    dist[i] = dist[i - 1] + (step < 5.0 ? step : 0.0);
  }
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

bool ErrorPlot(const std::vector<const RunTrace*>& traces, const std::string& path, std::string* error) {
  double xmax = 1, ymax = 0.5;
  std::vector<std::vector<std::pair<double, double>>> series;
  for (const auto* t : traces) {
    series.push_back(ErrorOverDistance(*t));
    for (const auto& [d, e] : series.back()) xmax = std::max(xmax, d);
  }
  ymax = 1.0;
  Svg svg(1000, 420, 0, xmax, 0, ymax, false);
  svg.Axes("distance travelled [m]", "planar error [m] (clipped at 1 m)", 0, xmax, 0, ymax);
  const char* colors[] = {kColorBoth, kColorVisual, kColorCurb, kColorNone};
  for (size_t i = 0; i < series.size(); ++i) {
    std::vector<std::pair<double, double>> clipped;
    for (const auto& [d, e] : series[i]) clipped.push_back({d, std::min(e, ymax)});
    svg.Polyline(clipped, colors[i % 4], 1.0, 0.8);
    svg.Text(70 + 200.0 * i, 20, traces[i]->system + " s" + std::to_string(traces[i]->session) + " on (s1)", "start",
             colors[i % 4]);
  }
  return svg.Save(path, error);
}

bool RecallPlot(const DemoResult& r, const std::string& path, std::string* error) {
  const int n = static_cast<int>(r.runs.size());
  double ymin = 100;
  for (const auto& run : r.runs) ymin = std::min(ymin, 100 * run.eval.recall);
  ymin = std::max(0.0, std::floor(ymin / 5) * 5 - 5);
  Svg svg(std::max(500, 60 + 45 * n), 420, 0, n, ymin, 100, false);
  svg.Axes("map / session (MOZARD green, VIZARD blue)", "recall [%]", 0, n, ymin, 100);
  for (int i = 0; i < n; ++i) {
    const auto& run = r.runs[i];
    svg.Rect(i + 0.1, ymin, 0.8, 100 * run.eval.recall - ymin, run.system == "MOZARD" ? kColorBoth : kColorVisual);
    svg.Text(svg.X(i + 0.5), 395, run.map_label + ":s" + std::to_string(run.session), "middle");
  }
  return svg.Save(path, error);
}

}  // namespace

std::string DemoResult::Table() const {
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
    std::snprintf(buf, sizeof(buf), "%-24s", "");
    s += buf;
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
    for (const char* system : {"MOZARD", "VIZARD"}) {
      for (int m : map_set) {
        std::snprintf(buf, sizeof(buf), "%-7s %-16s", m == *map_set.begin() ? system : "", MapLabel(m).c_str());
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
  // Runtime per module, over all runs of each system.
  out += "Runtime per call [ms] (calls-weighted mean; p99 = worst run's p99)\n";
  for (const char* system : {"MOZARD", "VIZARD"}) {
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
    for (const auto& [name, t] : agg) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), "  %-7s %-18s mean %7.2f  p99 %7.2f  (%lld calls)\n", system, name.c_str(),
                    t.mean_ms, t.p99_ms, static_cast<long long>(t.calls));
      out += buf;
    }
  }
  return out;
}

std::string DemoResult::ToJson() const {
  nlohmann::json j;
  j["timing_s"] = {{"simulation", sim_s}, {"mapping", mapping_s}, {"localization", localization_s}, {"total", total_s}};
  j["runs"] = nlohmann::json::array();
  for (const auto& r : runs) {
    nlohmann::json run;
    run["system"] = r.system;
    run["map"] = r.map_label;
    run["map_sessions"] = r.map_sessions;
    run["session"] = r.session_name;
    run["route"] = r.route;
    run["eval"] = nlohmann::json::parse(r.eval.ToJson());
    run["curb_recall"] = r.curb_recall;
    run["visual_recall"] = r.visual_recall;
    run["replay_wall_s"] = r.replay_wall_s;
    run["frames_per_s"] = r.frames_per_s;
    for (const auto& t : r.timings)
      run["timings_ms"][t.module] = {{"calls", t.calls}, {"mean", t.mean_ms}, {"p50", t.p50_ms}, {"p99", t.p99_ms}};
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
  for (const auto* t : last_runs) {
    const std::string name = "trajectory_" + t->system + "_s" + std::to_string(t->session) + ".svg";
    if (!TrajectoryPlot(city, *t, out_dir + "/" + name, error)) return false;
    images.push_back(name);
  }
  if (!ErrorPlot(last_runs, out_dir + "/error_over_distance.svg", error)) return false;
  if (!RecallPlot(result, out_dir + "/recall.svg", error)) return false;

  std::ofstream md(out_dir + "/report.md");
  md << "# MOZARD demo: the multi-session experiment (Table I) on the synthetic city\n\n";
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
  md << "\nTime: simulation " << Fmt("%.1f s", result.sim_s) << ", mapping " << Fmt("%.1f s", result.mapping_s)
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
