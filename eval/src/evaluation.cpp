// The evaluation harness (docs/evaluation.md).
#include "mozard/eval/evaluation.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace mozard::eval {
namespace {

using session::StampedPose;

constexpr double kRadToDeg = 180.0 / M_PI;

bool Fail(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

bool Sorted(const std::vector<StampedPose>& poses) {
  for (std::size_t i = 1; i < poses.size(); ++i)
    if (poses[i].stamp <= poses[i - 1].stamp) return false;
  return true;
}

double RotationAngleDeg(const Eigen::Quaterniond& q) { return LogSO3(q).norm() * kRadToDeg; }

/// The reference's cumulative planar travel, with gaps not counted.
class Travel {
 public:
  /// Travel is measured between anchor poses at least `min_step` apart (and spread linearly over
  /// the poses in between), so that the reference's own noise at 100 Hz, or while standing, does
  /// not count as travel.
  Travel(const std::vector<StampedPose>& ref, double max_gap_s, double min_step) : ref_(ref) {
    cumulative_.assign(ref.size(), 0.0);
    segment_.assign(ref.size(), 0);
    std::size_t anchor = 0;
    for (std::size_t i = 1; i < ref.size(); ++i) {
      const bool gap = (ref[i].stamp - ref[i - 1].stamp).ToSeconds() > max_gap_s;
      segment_[i] = segment_[i - 1] + (gap ? 1 : 0);
      gap_after_.push_back(gap);
      if (gap) {
        for (std::size_t k = anchor + 1; k < i; ++k) cumulative_[k] = cumulative_[anchor];
        cumulative_[i] = cumulative_[i - 1];
        anchor = i;
        continue;
      }
      const double d = (ref[i].pose.translation() - ref[anchor].pose.translation()).head<2>().norm();
      const bool last = i + 1 == ref.size() ||
                        (ref[i + 1].stamp - ref[i].stamp).ToSeconds() > max_gap_s;
      if (d >= min_step || last) {
        for (std::size_t k = anchor + 1; k <= i; ++k)
          cumulative_[k] = cumulative_[anchor] + d * static_cast<double>(k - anchor) / static_cast<double>(i - anchor);
        anchor = i;
      }
    }
    gap_after_.push_back(false);
  }

  double total() const { return cumulative_.empty() ? 0.0 : cumulative_.back(); }
  double at_index(std::size_t i) const { return cumulative_[i]; }
  int segment(std::size_t i) const { return segment_[i]; }

  /// Travel up to time t (linear within a step, constant across gaps, clamped at the ends).
  double At(Stamp t) const {
    if (t <= ref_.front().stamp) return 0.0;
    if (t >= ref_.back().stamp) return total();
    auto it = std::upper_bound(ref_.begin(), ref_.end(), t,
                               [](Stamp s, const StampedPose& p) { return s < p.stamp; });
    const std::size_t j = static_cast<std::size_t>(it - ref_.begin());
    const std::size_t i = j - 1;
    if (gap_after_[i]) return cumulative_[i];
    const double f = static_cast<double>((t - ref_[i].stamp).ns) /
                     static_cast<double>((ref_[j].stamp - ref_[i].stamp).ns);
    return cumulative_[i] + f * (cumulative_[j] - cumulative_[i]);
  }

 private:
  const std::vector<StampedPose>& ref_;
  std::vector<double> cumulative_;
  std::vector<int> segment_;
  std::vector<bool> gap_after_;
};

/// Index of the element of `v` (sorted by key) whose key is nearest to t, or -1 if empty.
template <typename T, typename Key>
long Nearest(const std::vector<T>& v, Stamp t, Key key) {
  if (v.empty()) return -1;
  auto it = std::lower_bound(v.begin(), v.end(), t, [&](const T& e, Stamp s) { return key(e) < s; });
  long j = static_cast<long>(it - v.begin());
  if (j == static_cast<long>(v.size())) return j - 1;
  if (j > 0 && (t - key(v[j - 1])).ns <= (key(v[j]) - t).ns) return j - 1;
  return j;
}

nlohmann::json StatsJson(const ErrorStats& s) {
  return {{"count", s.count}, {"mean", s.mean}, {"rmse", s.rmse},
          {"median", s.median}, {"p90", s.p90}, {"max", s.max}};
}

}  // namespace

bool EvalOptions::IsValid(std::string* error) const {
  if (!(max_time_difference_s >= 0 && max_time_difference_s < 10))
    return Fail(error, "max_time_difference_s: must be in [0, 10)");
  if (!(interpolate_max_gap_s >= 0 && interpolate_max_gap_s < 10))
    return Fail(error, "interpolate_max_gap_s: must be in [0, 10)");
  if (!(max_frame_hold_s > 0 && max_frame_hold_s <= 60))
    return Fail(error, "max_frame_hold_s: must be in (0, 60]");
  if (!(hold_frame_periods >= 0 && hold_frame_periods <= 10))
    return Fail(error, "hold_frame_periods: must be in [0, 10]");
  if (!(max_reference_gap_s > 0)) return Fail(error, "max_reference_gap_s: must be > 0");
  if (!(rpe_distance_m > 0)) return Fail(error, "rpe_distance_m: must be > 0");
  if (!(min_travel_step_m >= 0)) return Fail(error, "min_travel_step_m: must be >= 0");
  if (!(wrong_lateral_m > 0)) return Fail(error, "wrong_lateral_m: must be > 0");
  return true;
}

double Percentile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double rank = std::clamp(p, 0.0, 100.0) / 100.0 * static_cast<double>(values.size() - 1);
  const std::size_t lo = static_cast<std::size_t>(std::floor(rank));
  const std::size_t hi = std::min(values.size() - 1, lo + 1);
  const double f = rank - static_cast<double>(lo);
  return values[lo] + f * (values[hi] - values[lo]);
}

ErrorStats ComputeStats(const std::vector<double>& values) {
  ErrorStats s;
  s.count = static_cast<std::int64_t>(values.size());
  if (values.empty()) return s;
  double sum = 0, sum2 = 0;
  for (double v : values) {
    sum += v;
    sum2 += v * v;
    s.max = std::max(s.max, v);
  }
  s.mean = sum / values.size();
  s.rmse = std::sqrt(sum2 / values.size());
  s.median = Percentile(values, 50);
  s.p90 = Percentile(values, 90);
  return s;
}

bool Evaluate(const std::vector<StampedPose>& estimate, const std::vector<StampedPose>& reference,
              const std::vector<FrameStatus>* frames, const EvalOptions& options,
              EvalResult* result, std::string* error) {
  if (!options.IsValid(error)) return false;
  if (reference.size() < 2) return Fail(error, "reference: needs at least two poses");
  if (!Sorted(reference)) return Fail(error, "reference: stamps must increase strictly");
  if (!Sorted(estimate)) return Fail(error, "estimate: stamps must increase strictly");
  std::vector<FrameStatus> status;
  if (frames) {
    status = *frames;
    std::stable_sort(status.begin(), status.end(),
                     [](const FrameStatus& a, const FrameStatus& b) { return a.stamp < b.stamp; });
  } else {
    for (const StampedPose& e : estimate) status.push_back({e.stamp, true});
  }
  EvalResult r;
  r.reference_poses = static_cast<std::int64_t>(reference.size());
  r.estimate_poses = static_cast<std::int64_t>(estimate.size());
  r.frames = static_cast<std::int64_t>(status.size());

  // Recall over travelled distance.
  const Travel travel(reference, options.max_reference_gap_s, options.min_travel_step_m);
  r.reference_distance_m = travel.total();
  // The hold: max_frame_hold_s, or hold_frame_periods of the frames' median period when longer.
  std::vector<double> periods;
  for (std::size_t k = 1; k < status.size(); ++k)
    if (status[k].stamp > status[k - 1].stamp) periods.push_back((status[k].stamp - status[k - 1].stamp).ToSeconds());
  const double by_periods = periods.empty() ? 0.0 : options.hold_frame_periods * Percentile(periods, 50);
  r.frame_hold_s = std::max(options.max_frame_hold_s, std::min(by_periods, EvalOptions::kMaxPeriodHoldS));
  const Duration hold = Duration::FromSeconds(r.frame_hold_s);
  // A successful frame covers the travel until the next successful frame, at most `hold`: a
  // failed frame of one modality between two successes of another (a camera frame in a park
  // between two accepted curb frames) does not end the localization, a run of failures does.
  std::size_t next_success = status.size();
  for (std::size_t k = status.size(); k-- > 0;) {
    if (!status[k].localized) continue;
    ++r.localized_frames;
    Stamp end = status[k].stamp + hold;
    if (next_success < status.size()) end = std::min(end, status[next_success].stamp);
    r.localized_distance_m += travel.At(end) - travel.At(status[k].stamp);
    next_success = k;
  }
  // Clamped: the sum of covered pieces can exceed the total by rounding (1 + 3e-15).
  r.recall = r.reference_distance_m > 0
                 ? std::clamp(r.localized_distance_m / r.reference_distance_m, 0.0, 1.0)
                 : 0.0;

  // Association and pose errors.
  const std::int64_t tol = Duration::FromSeconds(options.max_time_difference_s).ns;
  std::vector<double> planar, lateral, along, orientation, full;
  struct Pair {
    std::size_t est, ref;  // ref: the nearest reference pose (for travel)
    Pose T_ref;            // the reference at the estimate's stamp (interpolated or nearest)
  };
  std::vector<Pair> pairs;
  for (std::size_t i = 0; i < estimate.size(); ++i) {
    const Stamp t = estimate[i].stamp;
    const long j = Nearest(reference, t, [](const StampedPose& p) { return p.stamp; });
    Pose R = reference[j].pose;
    bool associated = false;
    if (options.interpolate_max_gap_s > 0) {
      // The reference step around t (a <= t < b), when it is short enough.
      const auto b = std::upper_bound(reference.begin(), reference.end(), t,
                                      [](Stamp s, const StampedPose& p) { return s < p.stamp; });
      if (b != reference.begin() && b != reference.end()) {
        const StampedPose& a = *(b - 1);
        const double gap = (b->stamp - a.stamp).ToSeconds();
        if (gap <= options.interpolate_max_gap_s) {
          const double f = static_cast<double>((t - a.stamp).ns) / static_cast<double>((b->stamp - a.stamp).ns);
          R = Pose(a.pose.rotation().slerp(f, b->pose.rotation()).normalized(),
                   (1 - f) * a.pose.translation() + f * b->pose.translation());
          associated = true;
          r.interpolated += t != a.stamp ? 1 : 0;
        }
      }
    }
    if (!associated) associated = std::llabs((reference[j].stamp - t).ns) <= tol;
    if (!associated) {
      ++r.without_reference;
      continue;
    }
    ++r.associated;
    if (frames) {
      const long f = Nearest(status, estimate[i].stamp, [](const FrameStatus& s) { return s.stamp; });
      if (f < 0 || std::llabs((status[f].stamp - estimate[i].stamp).ns) > tol) {
        ++r.without_status;
        continue;
      }
      if (!status[f].localized) {
        ++r.not_localized;
        continue;
      }
    }
    const Pose& E = estimate[i].pose;
    const Eigen::Vector3d d = E.translation() - R.translation();
    planar.push_back(d.head<2>().norm());
    const Eigen::Vector3d d_R = R.rotation().conjugate() * d;
    lateral.push_back(std::abs(d_R.y()));
    along.push_back(std::abs(d_R.x()));
    r.wrong_lateral += lateral.back() > options.wrong_lateral_m ? 1 : 0;
    orientation.push_back(RotationAngleDeg(R.rotation().conjugate() * E.rotation()));
    full.push_back(d.norm());
    pairs.push_back({i, static_cast<std::size_t>(j), R});
  }
  r.evaluated = static_cast<std::int64_t>(pairs.size());
  r.planar_m = ComputeStats(planar);
  r.lateral_m = ComputeStats(lateral);
  r.along_m = ComputeStats(along);
  r.orientation_deg = ComputeStats(orientation);
  r.ate_rmse_m = ComputeStats(full).rmse;
  r.ate_planar_rmse_m = r.planar_m.rmse;

  // RPE: pairs of evaluated poses rpe_distance_m of reference travel apart, within one segment.
  std::vector<double> rpe_t, rpe_r;
  std::size_t j = 0;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    const double di = travel.at_index(pairs[i].ref);
    j = std::max(j, i + 1);
    while (j < pairs.size() && travel.at_index(pairs[j].ref) - di < options.rpe_distance_m) ++j;
    if (j >= pairs.size()) break;
    const double dj = travel.at_index(pairs[j].ref);
    if (travel.segment(pairs[i].ref) != travel.segment(pairs[j].ref)) continue;
    if (dj - di > 1.5 * options.rpe_distance_m) continue;  // estimates missing in between
    const Pose dE = estimate[pairs[i].est].pose.inverse() * estimate[pairs[j].est].pose;
    const Pose dR = pairs[i].T_ref.inverse() * pairs[j].T_ref;
    const Pose err = dR.inverse() * dE;
    rpe_t.push_back(err.translation().norm());
    rpe_r.push_back(RotationAngleDeg(err.rotation()));
  }
  r.rpe_translation_m = ComputeStats(rpe_t);
  r.rpe_rotation_deg = ComputeStats(rpe_r);
  r.options = options;
  *result = r;
  return true;
}

std::string EvalResult::BriefReport() const {
  return fmt::format(
      "recall {:.2f} % of {:.0f} m, planar {:.3f} [{:.3f}] m, lateral {:.3f} [{:.3f}] m, "
      "orientation {:.2f} [{:.2f}] deg (median [p90], {} poses)",
      100.0 * recall, reference_distance_m, planar_m.median, planar_m.p90, lateral_m.median,
      lateral_m.p90, orientation_deg.median, orientation_deg.p90, evaluated);
}

std::string EvalResult::FullReport() const {
  std::ostringstream os;
  auto line = [&os](const char* name, const ErrorStats& s, const char* unit) {
    os << fmt::format("  {:<16} median {:.4f}  p90 {:.4f}  mean {:.4f}  rmse {:.4f}  max {:.4f} {} (n={})\n",
                      name, s.median, s.p90, s.mean, s.rmse, s.max, unit, s.count);
  };
  os << fmt::format("reference {} poses, {:.1f} m travelled; estimate {} poses; {} frames ({} localized)\n",
                    reference_poses, reference_distance_m, estimate_poses, frames, localized_frames);
  os << fmt::format("evaluated {} of {} estimated poses ({} with the reference interpolated, gaps up to {:.2f} s)",
                    evaluated, estimate_poses, interpolated, options.interpolate_max_gap_s);
  if (evaluated == estimate_poses) {
    os << "\n";
  } else {
    os << "; not evaluated:";
    std::string sep = " ";
    auto why = [&](std::int64_t n, const std::string& text) {
      if (n == 0) return;
      os << sep << n << " " << text;
      sep = ", ";
    };
    why(without_reference, fmt::format("without a reference at their stamp (none within {:.3f} s and no "
                                       "reference step of at most {:.2f} s around it)",
                                       options.max_time_difference_s, options.interpolate_max_gap_s));
    why(not_localized, "not localized (frames)");
    why(without_status, fmt::format("without a frame status within {:.3f} s", options.max_time_difference_s));
    os << "\n";
  }
  os << fmt::format("recall           {:.2f} % ({:.1f} of {:.1f} m; a localized frame covers {:.2f} s)\n",
                    100.0 * recall, localized_distance_m, reference_distance_m, frame_hold_s);
  line("planar error", planar_m, "m");
  line("lateral error", lateral_m, "m");
  line("along-track", along_m, "m");
  os << fmt::format("  wrong lateral    {} localized poses more than {:.2f} m off laterally\n",
                    wrong_lateral, options.wrong_lateral_m);
  line("orientation", orientation_deg, "deg");
  os << fmt::format("  ATE (no alignment) rmse {:.4f} m 3D, {:.4f} m planar\n", ate_rmse_m, ate_planar_rmse_m);
  os << fmt::format("  RPE over {:.1f} m:\n", options.rpe_distance_m);
  line("  translation", rpe_translation_m, "m");
  line("  rotation", rpe_rotation_deg, "deg");
  return os.str();
}

std::string EvalResult::ToJson() const {
  nlohmann::json j;
  j["reference_poses"] = reference_poses;
  j["estimate_poses"] = estimate_poses;
  j["frames"] = frames;
  j["localized_frames"] = localized_frames;
  j["associated"] = associated;
  j["interpolated"] = interpolated;
  j["without_reference"] = without_reference;
  j["not_localized"] = not_localized;
  j["without_status"] = without_status;
  j["evaluated"] = evaluated;
  j["frame_hold_s"] = frame_hold_s;
  j["reference_distance_m"] = reference_distance_m;
  j["localized_distance_m"] = localized_distance_m;
  j["recall"] = recall;
  j["planar_m"] = StatsJson(planar_m);
  j["lateral_m"] = StatsJson(lateral_m);
  j["along_m"] = StatsJson(along_m);
  j["wrong_lateral"] = wrong_lateral;
  j["wrong_lateral_m"] = options.wrong_lateral_m;
  j["orientation_deg"] = StatsJson(orientation_deg);
  j["ate_rmse_m"] = ate_rmse_m;
  j["ate_planar_rmse_m"] = ate_planar_rmse_m;
  j["rpe_distance_m"] = options.rpe_distance_m;
  j["rpe_translation_m"] = StatsJson(rpe_translation_m);
  j["rpe_rotation_deg"] = StatsJson(rpe_rotation_deg);
  j["options"] = {{"max_time_difference_s", options.max_time_difference_s},
                  {"interpolate_max_gap_s", options.interpolate_max_gap_s},
                  {"max_frame_hold_s", options.max_frame_hold_s},
                  {"hold_frame_periods", options.hold_frame_periods},
                  {"max_reference_gap_s", options.max_reference_gap_s},
                  {"rpe_distance_m", options.rpe_distance_m},
                  {"min_travel_step_m", options.min_travel_step_m}};
  return j.dump(2);
}

bool ReadFramesJsonl(const std::string& path, std::vector<FrameStatus>* frames, std::string* error) {
  std::ifstream in(path);
  if (!in) return Fail(error, fmt::format("{}: cannot open", path));
  frames->clear();
  std::string text;
  int line = 0;
  while (std::getline(in, text)) {
    ++line;
    if (text.find_first_not_of(" \t\r") == std::string::npos) continue;
    const nlohmann::json j = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded() || !j.is_object())
      return Fail(error, fmt::format("{}:{}: not a JSON object", path, line));
    auto stamp = j.find("stamp");
    if (stamp == j.end() || !stamp->is_number_integer())
      return Fail(error, fmt::format("{}:{}: \"stamp\" (integer nanoseconds) missing", path, line));
    auto localized = j.find("localized");
    if (localized == j.end() || !localized->is_boolean())
      return Fail(error, fmt::format("{}:{}: \"localized\" (true/false) missing", path, line));
    frames->push_back({Stamp(stamp->get<std::int64_t>()), localized->get<bool>()});
  }
  std::stable_sort(frames->begin(), frames->end(),
                   [](const FrameStatus& a, const FrameStatus& b) { return a.stamp < b.stamp; });
  // Several lines at one stamp (one per modality): localized if any of them is.
  std::vector<FrameStatus> merged;
  for (const FrameStatus& f : *frames) {
    if (!merged.empty() && merged.back().stamp == f.stamp) {
      merged.back().localized = merged.back().localized || f.localized;
    } else {
      merged.push_back(f);
    }
  }
  *frames = merged;
  return true;
}

}  // namespace mozard::eval
