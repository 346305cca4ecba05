#pragma once
// Internal: pcl::NormalDistributionsTransform behind a PCL-free interface (PCL headers stay in
// pcl_ndt.cpp). The reference implementation of the curb registration (the paper's choice).

#include <memory>
#include <vector>

#include <Eigen/Core>

#include "mozard/curbstones/ndt.h"
#include "mozard/pose.h"

namespace mozard::curbstones {

class PclNdt {
 public:
  /// Builds PCL's target voxel grid from the map points (once per reference).
  PclNdt(const NdtOptions& options, const std::vector<Eigen::Vector3f>& map_points_M);
  ~PclNdt();
  PclNdt(const PclNdt&) = delete;
  PclNdt& operator=(const PclNdt&) = delete;

  struct Result {
    Pose T_MS;               ///< the 6-DoF estimate
    int iterations = 0;
    bool converged = false;
    double probability = 0;  ///< getTransformationLikelihood()
  };
  /// Aligns source points (frame S) starting from `initial_T_MS`.
  Result Align(const std::vector<Eigen::Vector3f>& points_S, const Pose& initial_T_MS);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mozard::curbstones
