#include "mozard/curbstones/sanity_check.h"

#include <cmath>
#include <cstdio>

#include "mozard/core/config.h"

namespace mozard::curbstones {

bool SanityCheckOptions::IsValid(std::string* error) const {
  auto fail = [&](const char* message) { return (*error = message, false); };
  if (min_input_points < 3) return fail("min_input_points: must be >= 3");
  if (min_map_points < 3) return fail("min_map_points: must be >= 3");
  if (!(min_score >= 0.0)) return fail("min_score: must be >= 0");
  if (!(max_correction_m > 0.0)) return fail("max_correction: must be > 0 m");
  if (!(max_correction_yaw_rad > 0.0 && max_correction_yaw_rad <= M_PI)) {
    return fail("max_correction_yaw_deg: must be in (0, 180]");
  }
  return true;
}

void ReadOptions(config::Section& section, SanityCheckOptions* options) {
  section.Get("min_input_points", &options->min_input_points);
  section.Get("min_map_points", &options->min_map_points);
  section.Get("min_score", &options->min_score);
  section.Get("max_correction", &options->max_correction_m);
  double yaw_deg = options->max_correction_yaw_rad * 180.0 / M_PI;
  section.Get("max_correction_yaw_deg", &yaw_deg);
  options->max_correction_yaw_rad = yaw_deg * M_PI / 180.0;
  section.Validate([&](std::string* e) { return options->IsValid(e); });
}

SanityCheck::SanityCheck(const SanityCheckOptions& options) : options_(options) {}

bool SanityCheck::CheckCounts(int input_points, int map_points, std::string* reason) const {
  if (input_points < options_.min_input_points) {
    *reason = "too few input curb points: " + std::to_string(input_points) + " < " +
              std::to_string(options_.min_input_points);
    return false;
  }
  if (map_points < options_.min_map_points) {
    *reason = "too few map curb points: " + std::to_string(map_points) + " < " +
              std::to_string(options_.min_map_points);
    return false;
  }
  return true;
}

bool SanityCheck::CheckAlignment(double score, const PlanarCorrection& c,
                                 std::string* reason) const {
  char buffer[160];
  if (!(score >= options_.min_score)) {
    std::snprintf(buffer, sizeof(buffer), "NDT score %.3f below P_min %.3f", score,
                  options_.min_score);
    *reason = buffer;
    return false;
  }
  const double t = std::hypot(c.x, c.y);
  if (t > options_.max_correction_m) {
    std::snprintf(buffer, sizeof(buffer), "correction %.2f m exceeds max_correction %.2f m", t,
                  options_.max_correction_m);
    *reason = buffer;
    return false;
  }
  if (std::abs(c.yaw) > options_.max_correction_yaw_rad) {
    std::snprintf(buffer, sizeof(buffer), "yaw correction %.2f deg exceeds %.2f deg",
                  std::abs(c.yaw) * 180.0 / M_PI, options_.max_correction_yaw_rad * 180.0 / M_PI);
    *reason = buffer;
    return false;
  }
  return true;
}

}  // namespace mozard::curbstones
