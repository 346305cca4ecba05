#pragma once
/// \file Open cubic B-splines with clamped knots (the stored form is mozard::CurbSpline of
/// map_elements.h): evaluation by de Boor's algorithm, derivatives, basis functions for fitting,
/// and the run-time `SplineSampler` that turns splines into the map point cloud (paper §III-C,
/// "Spline Sampling": points spatially uniform along the curve, clipped to the query disc).
///
/// The parameter domain of a clamped spline is [knots[degree], knots[n]] (n = #control points);
/// splines made here use [0, 1].

#include <string>
#include <vector>

#include <Eigen/Core>

#include "mozard/map_elements.h"

namespace mozard::curbstones {

/// Checks the invariants of a stored spline: degree >= 1, at least degree + 1 control points,
/// knots.size() == control_points.size() + degree + 1, non-decreasing knots, a non-empty domain,
/// finite values. The message names the broken rule.
bool IsValidSpline(const CurbSpline& spline, std::string* error);

/// A clamped knot vector with uniformly spaced interior knots on [0, 1]:
/// degree + 1 zeros, n - degree - 1 interior knots, degree + 1 ones (n = control point count).
std::vector<double> ClampedUniformKnots(int control_point_count, int degree);

/// The parameter domain [u_min, u_max] of a valid spline.
void SplineDomain(const CurbSpline& spline, double* u_min, double* u_max);

/// The knot span index k with knots[k] <= u < knots[k+1] (u clamped to the domain; at the end of
/// the domain the last non-empty span).
int FindSpan(const std::vector<double>& knots, int degree, int control_point_count, double u);

/// The degree + 1 non-zero basis functions N_{span-degree..span, degree}(u) (Cox-de Boor).
void BasisFunctions(const std::vector<double>& knots, int degree, int span, double u,
                    double* values);

/// The point of the curve at u (de Boor's algorithm; u clamped to the domain).
Eigen::Vector3d Evaluate(const CurbSpline& spline, double u);

/// The `order`-th derivative dC/du at u (order 0 is Evaluate; order > degree is zero).
Eigen::Vector3d Derivative(const CurbSpline& spline, double u, int order = 1);

/// Arc length of the curve, integrated with Gauss-Legendre quadrature per knot span.
double ArcLength(const CurbSpline& spline);

/// Axis-aligned bounding box of the control points: by the convex-hull property it contains the
/// curve (used for the map's R*Tree and for quick rejection in sampling).
void ControlPointBox(const CurbSpline& spline, Eigen::Vector3d* box_min, Eigen::Vector3d* box_max);

/// Options of the run-time spline sampling.
struct SplineSamplerOptions {
  double spacing_m = 0.30;        ///< arc-length distance between consecutive samples [m]
  int table_steps_per_span = 16;  ///< resolution of the u -> arc-length table per knot span

  bool IsValid(std::string* error) const;
};

/// Samples curb splines uniformly in arc length, at `spacing_m`, and keeps the samples inside a
/// query disc (xy distance to its centre <= radius). The first sample of a spline is at arc
/// length 0 (its start), the others follow at `spacing_m`; the end point is added when the last
/// regular sample is more than spacing/2 before it. Deterministic: the same spline gives the same
/// samples whatever the disc, so clouds of overlapping queries agree.
///
/// Thread-safe (const, no state besides the options). Invalid splines are skipped (counted).
class SplineSampler {
 public:
  explicit SplineSampler(const SplineSamplerOptions& options = SplineSamplerOptions());

  const SplineSamplerOptions& options() const { return options_; }

  /// All samples of one spline (no clipping), appended to `out`. Returns the number appended.
  int Sample(const CurbSpline& spline, std::vector<Eigen::Vector3f>* out) const;

  /// Samples of one spline inside `disc`, appended to `out`. Returns the number appended.
  int Sample(const CurbSpline& spline, const Disc& disc, std::vector<Eigen::Vector3f>* out) const;

  /// Samples of many splines inside `disc`, appended to `out`; splines whose control-point box
  /// misses the disc are skipped cheaply. Returns the number appended; `invalid` (optional)
  /// receives the number of splines skipped because IsValidSpline failed.
  int Sample(const std::vector<CurbSpline>& splines, const Disc& disc,
             std::vector<Eigen::Vector3f>* out, int* invalid = nullptr) const;

 private:
  SplineSamplerOptions options_;
};

/// The raw fallback points of `sets` inside `disc` (xy), appended to `out`: so the map cloud of a
/// query is Sample(splines) + ClipPoints(point sets). Returns the number appended.
int ClipPoints(const std::vector<CurbPoints>& sets, const Disc& disc,
               std::vector<Eigen::Vector3f>* out);

}  // namespace mozard::curbstones
