#pragma once
/// \file The evaluation harness: the paper's metrics for an estimated trajectory against a
/// reference (docs/evaluation.md).
///
///   recall        fraction of the reference's travelled (planar) distance covered by frames that
///                 localized successfully
///   planar error  |(p_est - p_ref)_xy|                            median, p90, RMSE (= planar ATE)
///   lateral error |y of R_ref^T (p_est - p_ref)|  (reference body frame)       median, p90
///   along-track   |x of R_ref^T (p_est - p_ref)|  (along the driving direction) median, p90
///   orientation   angle of R_ref^T R_est [deg]                                 median, p90
///   ATE           RMSE of |p_est - p_ref| (3D) with NO alignment: the map frame is shared
///   RPE           over `rpe_distance_m` of reference travel: translation [m] and rotation [deg]
///
/// In-process use (the demo):  eval::EvalResult r; eval::Evaluate(est, ref, &frames, {}, &r, &err);
/// r.ToJson() / r.BriefReport() / r.FullReport().

#include <cstdint>
#include <string>
#include <vector>

#include "mozard/core/session.h"
#include "mozard/stamp.h"

namespace mozard::eval {

/// One line of FRAMES.jsonl: did the localizer succeed at this frame?
/// {"stamp": <int ns>, "localized": <bool>, ...}; other fields are ignored here.
struct FrameStatus {
  Stamp stamp;
  bool localized = false;
};

struct EvalOptions {
  /// Without an interpolated reference (below), an estimate is associated with the nearest
  /// reference pose within this time [s].
  double max_time_difference_s = 0.01;
  /// > 0: an estimate between two reference poses at most this far apart [s] is compared with the
  /// reference interpolated at its stamp (linear position, slerp rotation), as evo does for
  /// ground truth not synchronized with the sensors (KITTI's OXTS packets come 0.03-0.2 s apart
  /// and at other stamps than the cameras); estimates outside such a step fall back to
  /// `max_time_difference_s`. 0: nearest pose only.
  double interpolate_max_gap_s = 0.25;
  /// A successful frame localizes the travel until the next successful frame, but at most this
  /// long [s] (1.5 periods of the 10 Hz sensors); failed frames in between do not cut it short;
  /// reference travel not covered by a successful frame counts as not localized.
  double max_frame_hold_s = 0.15;
  /// > 0: the hold is at least this many frame periods (the median time between the frames'
  /// stamps), up to kMaxPeriodHoldS, for sensors slower than 10 Hz: a 5 Hz camera's frames each
  /// hold 0.3 s, not 0.15 s, which counted 71 % recall for KITTI's every second image with every
  /// frame localized. 0: max_frame_hold_s alone (a fixed hold).
  double hold_frame_periods = 1.5;
  /// The frame periods lengthen the hold to at most this [s] (sensors of 3 Hz and faster).
  static constexpr double kMaxPeriodHoldS = 0.5;
  /// Reference steps longer than this [s] are gaps (no travel counted, e.g. between the routes).
  double max_reference_gap_s = 1.0;
  /// Distance of reference travel over which the RPE is computed [m].
  double rpe_distance_m = 10.0;
  /// A localized pose laterally farther than this from the reference is a wrong lock [m]
  /// (EvalResult::wrong_lateral): "localized" in the wrong lane or street.
  double wrong_lateral_m = 0.5;
  /// Travel is summed between reference poses at least this far apart [m], so that the noise of
  /// a 100 Hz RTK reference (and jitter while standing) does not count as distance.
  double min_travel_step_m = 0.5;

  bool IsValid(std::string* error) const;
};

/// Robust statistics of one error.
struct ErrorStats {
  std::int64_t count = 0;
  double mean = 0, rmse = 0, median = 0, p90 = 0, max = 0;
};

/// Percentile p in [0, 100] of `values` with linear interpolation between order statistics
/// (rank = p/100 * (n-1), as numpy's default). 0 for an empty vector.
double Percentile(std::vector<double> values, double p);
ErrorStats ComputeStats(const std::vector<double>& values);

struct EvalResult {
  EvalOptions options;                 ///< what the result was computed with
  std::int64_t reference_poses = 0;
  std::int64_t estimate_poses = 0;
  std::int64_t frames = 0;             ///< status lines (or estimate poses without frames)
  std::int64_t localized_frames = 0;
  std::int64_t associated = 0;         ///< estimates with a reference (interpolated or near)
  std::int64_t interpolated = 0;       ///< of which the reference was interpolated
  std::int64_t evaluated = 0;          ///< associated and localized: the poses errors are over
  /// Why the other estimates were not evaluated: no reference at their stamp (none within the
  /// tolerance, none interpolated: a reference gap or beyond its ends); their frame was not
  /// localized; no frame status at their stamp (FRAMES.jsonl of another run).
  std::int64_t without_reference = 0, not_localized = 0, without_status = 0;
  double frame_hold_s = 0;             ///< how long a localized frame covered (the options')
  double reference_distance_m = 0;
  double localized_distance_m = 0;
  double recall = 0;                   ///< localized_distance_m / reference_distance_m, in [0, 1]
  ErrorStats planar_m, lateral_m, orientation_deg;
  ErrorStats along_m;  ///< |x of R_ref^T (p_est - p_ref)|: what curbs on a straight street leave open
  /// Evaluated (localized) poses laterally more than options.wrong_lateral_m off.
  std::int64_t wrong_lateral = 0;
  double ate_rmse_m = 0;               ///< 3D, no alignment
  double ate_planar_rmse_m = 0;        ///< = planar_m.rmse
  ErrorStats rpe_translation_m, rpe_rotation_deg;

  std::string BriefReport() const;
  std::string FullReport() const;
  /// The JSON written by `mozard eval --json` (docs/evaluation.md).
  std::string ToJson() const;
};

/// Evaluates `estimate` against `reference` (both sorted by stamp, as ReadTum guarantees).
/// `frames` may be null: every estimated pose then counts as a localized frame. Returns false
/// with a message when an input is empty or unsorted or options are invalid.
bool Evaluate(const std::vector<session::StampedPose>& estimate,
              const std::vector<session::StampedPose>& reference,
              const std::vector<FrameStatus>* frames, const EvalOptions& options,
              EvalResult* result, std::string* error);

/// Reads FRAMES.jsonl: one JSON object per line with "stamp" (integer ns) and "localized"
/// (bool); blank lines are skipped; errors name the file and line. Sorted by stamp on return.
bool ReadFramesJsonl(const std::string& path, std::vector<FrameStatus>* frames, std::string* error);

}  // namespace mozard::eval
