#include "pcl_ndt.h"

#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/ndt.h>

namespace mozard::curbstones {

namespace {
pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const std::vector<Eigen::Vector3f>& points) {
  pcl::PointCloud<pcl::PointXYZ>::Ptr cloud(new pcl::PointCloud<pcl::PointXYZ>);
  cloud->reserve(points.size());
  for (const Eigen::Vector3f& p : points) cloud->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  return cloud;
}
}  // namespace

struct PclNdt::Impl {
  pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt;
};

PclNdt::PclNdt(const NdtOptions& options, const std::vector<Eigen::Vector3f>& map_points_M)
    : impl_(std::make_unique<Impl>()) {
  // PCL default 6 would drop 1 m cells of 0.30 m spline samples; must precede the target.
  impl_->ndt.setMinPointPerVoxel(static_cast<unsigned>(options.min_points_per_cell));
  impl_->ndt.setResolution(static_cast<float>(options.resolution_m));
  impl_->ndt.setOulierRatio(options.outlier_ratio);
  impl_->ndt.setTransformationEpsilon(options.transformation_epsilon);
  impl_->ndt.setStepSize(0.1);  // PCL's default line-search step bound
  impl_->ndt.setMaximumIterations(options.max_iterations);
  impl_->ndt.setInputTarget(ToPcl(map_points_M));
}

PclNdt::~PclNdt() = default;

PclNdt::Result PclNdt::Align(const std::vector<Eigen::Vector3f>& points_S,
                             const Pose& initial_T_MS) {
  Result r;
  impl_->ndt.setInputSource(ToPcl(points_S));
  pcl::PointCloud<pcl::PointXYZ> aligned;
  impl_->ndt.align(aligned, initial_T_MS.matrix().cast<float>());
  const Eigen::Matrix4d m = impl_->ndt.getFinalTransformation().cast<double>();
  Eigen::Isometry3d iso = Eigen::Isometry3d::Identity();
  // Re-orthonormalize the float rotation before it becomes a unit quaternion.
  iso.linear() = Eigen::Quaterniond(m.topLeftCorner<3, 3>()).normalized().toRotationMatrix();
  iso.translation() = m.topRightCorner<3, 1>();
  r.T_MS = Pose(iso);
  r.iterations = impl_->ndt.getFinalNumIteration();
  r.converged = impl_->ndt.hasConverged();
  r.probability = impl_->ndt.getTransformationLikelihood();
  return r;
}

}  // namespace mozard::curbstones
