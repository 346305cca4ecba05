#include "mozard/curbstones/curb_labels.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>

#include "mozard/core/session.h"

namespace mozard::curbstones {
namespace {

// Distance from p to the segment [a, b].
double SegmentDistance(const Eigen::Vector2d& p, const Eigen::Vector2d& a,
                       const Eigen::Vector2d& b) {
  const Eigen::Vector2d d = b - a;
  const double len2 = d.squaredNorm();
  const double t = len2 > 0 ? std::clamp((p - a).dot(d) / len2, 0.0, 1.0) : 0.0;
  return (p - (a + t * d)).norm();
}

double PolylineDistance(const Eigen::Vector2d& p, const LabelledCurb& curb) {
  double best = std::numeric_limits<double>::infinity();
  for (size_t k = 0; k + 1 < curb.vertices.size(); ++k) {
    best = std::min(best, SegmentDistance(p, curb.vertices[k], curb.vertices[k + 1]));
  }
  return best;
}

}  // namespace

bool ReadCurbLabels(const std::string& path, std::vector<LabelledScan>* scans, std::string* error) {
  std::ifstream in(path);
  if (!in) {
    if (error) *error = path + ": cannot open the curb labels";
    return false;
  }
  auto fail = [&](int line, const std::string& what) {
    if (error) *error = fmt::format("{}:{}: {}", path, line, what);
    return false;
  };
  std::vector<LabelledScan> out;
  std::map<std::pair<std::string, int>, std::pair<size_t, size_t>> where;  // (scan, id) -> index
  std::string line;
  int number = 0;
  bool header = true;
  while (std::getline(in, line)) {
    ++number;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line[0] == '#') continue;
    if (header) {
      if (line != "scan,polyline,side,x_m,y_m") {
        return fail(number, "header must be 'scan,polyline,side,x_m,y_m'");
      }
      header = false;
      continue;
    }
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string field;
    while (std::getline(ss, field, ',')) f.push_back(field);
    if (f.size() != 5)
      return fail(number, "needs 5 comma-separated fields: scan,polyline,side,x_m,y_m");
    int id = 0;
    double x = 0, y = 0;
    try {
      size_t used = 0;
      id = std::stoi(f[1], &used);
      if (used != f[1].size()) throw std::invalid_argument(f[1]);
      x = std::stod(f[3], &used);
      if (used != f[3].size()) throw std::invalid_argument(f[3]);
      y = std::stod(f[4], &used);
      if (used != f[4].size()) throw std::invalid_argument(f[4]);
    } catch (const std::exception&) {
      return fail(number, "polyline must be an integer and x_m, y_m numbers");
    }
    if (!std::isfinite(x) || !std::isfinite(y)) return fail(number, "x_m, y_m must be finite");
    if (f[2] != "left" && f[2] != "right") return fail(number, "side must be left or right");
    const bool left = f[2] == "left";
    if ((left && y <= 0) || (!left && y >= 0)) {
      return fail(number, "a left curb vertex needs y > 0, a right one y < 0");
    }
    auto it = where.find({f[0], id});
    if (it == where.end()) {
      size_t s = 0;
      while (s < out.size() && out[s].scan != f[0]) ++s;
      if (s == out.size()) out.push_back({f[0], {}});
      out[s].curbs.push_back({id, left, {}});
      it =
          where.emplace(std::make_pair(f[0], id), std::make_pair(s, out[s].curbs.size() - 1)).first;
    }
    LabelledCurb& curb = out[it->second.first].curbs[it->second.second];
    if (curb.left != left) return fail(number, "a polyline changes its side");
    curb.vertices.emplace_back(x, y);
  }
  if (header) return fail(number, "no header line");
  for (const auto& s : out) {
    for (const auto& c : s.curbs) {
      if (c.vertices.size() < 2) {
        if (error)
          *error = fmt::format("{}: {} polyline {}: needs at least 2 vertices", path, s.scan, c.id);
        return false;
      }
    }
  }
  *scans = std::move(out);
  return true;
}

bool ReadKittiScanFile(const std::string& path, std::vector<LidarPoint>* points,
                       std::string* error) {
  return session::ReadKittiScan(path, points, error);
}

void CurbScore::Add(const CurbScore& o) {
  label_samples += o.label_samples;
  label_samples_found += o.label_samples_found;
  evaluated_detections += o.evaluated_detections;
  correct_detections += o.correct_detections;
}

std::string CurbScore::BriefReport() const {
  return fmt::format("recall {:.3f} ({}/{} labelled samples), precision {:.3f} ({}/{} detections)",
                     Recall(), label_samples_found, label_samples, Precision(), correct_detections,
                     evaluated_detections);
}

CurbScore ScoreCurbDetections(const LabelledScan& labels,
                              const std::vector<Eigen::Vector3f>& detections,
                              const CurbScoreOptions& o) {
  CurbScore score;
  std::vector<Eigen::Vector2d> det;
  det.reserve(detections.size());
  for (const auto& d : detections) det.emplace_back(d.x(), d.y());
  // Recall: samples along the polylines.
  for (const auto& curb : labels.curbs) {
    for (size_t k = 0; k + 1 < curb.vertices.size(); ++k) {
      const Eigen::Vector2d a = curb.vertices[k], b = curb.vertices[k + 1];
      const double len = (b - a).norm();
      const int n = std::max(1, int(std::ceil(len / o.sample_spacing_m)));
      const bool last = k + 2 == curb.vertices.size();
      for (int i = 0; i < n + (last ? 1 : 0); ++i) {
        const Eigen::Vector2d s = a + (b - a) * (double(i) / n);
        ++score.label_samples;
        for (const auto& d : det) {
          if ((d - s).squaredNorm() <= o.recall_distance_m * o.recall_distance_m) {
            ++score.label_samples_found;
            break;
          }
        }
      }
    }
  }
  // Precision: detections between the first and last vertex of a labelled curb on their side.
  for (const auto& d : det) {
    bool evaluated = false;
    for (const auto& curb : labels.curbs) {
      if ((d.y() > 0) != curb.left) continue;
      const Eigen::Vector2d a = curb.vertices.front(), chord = curb.vertices.back() - a;
      const double t = (d - a).dot(chord) / chord.squaredNorm();
      if (t >= 0.0 && t <= 1.0) evaluated = true;
    }
    if (!evaluated) continue;
    ++score.evaluated_detections;
    double best = std::numeric_limits<double>::infinity();
    for (const auto& curb : labels.curbs) best = std::min(best, PolylineDistance(d, curb));
    if (best <= o.precision_distance_m) ++score.correct_detections;
  }
  return score;
}

}  // namespace mozard::curbstones
