#include "mozard/server/factors.h"
#include "mozard/core/linalg.h"

#include <cmath>

#include <ceres/manifold.h>
#include <ceres/sized_cost_function.h>

namespace mozard::server {
namespace {

template <int N>
Eigen::Matrix<double, N, N> SqrtOfPsd(const Eigen::Matrix<double, N, N>& information) {
  const Eigen::Matrix<double, N, N> symmetric = 0.5 * (information + information.transpose());
  const linalg::SymmetricEigen<N> eig = linalg::EigenSymmetric(symmetric);
  const Eigen::Matrix<double, N, 1> roots = eig.values.cwiseMax(0.0).cwiseSqrt();
  return roots.asDiagonal() * eig.vectors.transpose();
}

/// Ceres' EigenQuaternionManifold uses q' = [cos|d|, sin|d| d/|d|] * q: a left increment whose
/// rotation vector is 2 d. With R' = R Exp(phi) (pose.h) this gives phi = 2 R^T d, and rho = R^T dp.
Matrix6d TangentToBody(const Eigen::Quaterniond& q_MB) {
  const Eigen::Matrix3d Rt = q_MB.toRotationMatrix().transpose();
  Matrix6d J = Matrix6d::Zero();
  J.topLeftCorner<3, 3>() = Rt;
  J.bottomRightCorner<3, 3>() = 2.0 * Rt;
  return J;
}

using RowMajor63 = Eigen::Matrix<double, 6, 3, Eigen::RowMajor>;
using RowMajor64 = Eigen::Matrix<double, 6, 4, Eigen::RowMajor>;
using RowMajor33 = Eigen::Matrix<double, 3, 3, Eigen::RowMajor>;

Eigen::Matrix3d Hat(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

/// The PlusJacobian M (4x3) of EigenQuaternionManifold at q (x y z w): d(Exp(d) q)/dd at d = 0.
Eigen::Matrix<double, 4, 3> PlusJacobian(const double* q) {
  Eigen::Matrix<double, 4, 3, Eigen::RowMajor> m;
  static const ceres::EigenQuaternionManifold manifold;
  manifold.PlusJacobian(q, m.data());
  return m;
}

/// Writes the ambient Jacobian J_tangent * M^T of a quaternion block (6x4, row-major).
void WriteQuaternionJacobian(const Eigen::Matrix<double, 6, 3>& tangent, const double* q,
                             double* out) {
  Eigen::Map<RowMajor64>{out} = tangent * PlusJacobian(q).transpose();
}

/// Absolute pose: r = S [R_m^T (t - t_m); Log(R_m^T R)].
class PoseCost final : public ceres::SizedCostFunction<6, 3, 4> {
 public:
  PoseCost(const Pose& measured, const Matrix6d& sqrt_information)
      : t_m_(measured.translation()),
        q_m_conj_(measured.rotation().normalized().conjugate()),
        sqrt_information_(sqrt_information) {}

  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::Vector3d> t(x[0]);
    const Eigen::Map<const Eigen::Quaterniond> q(x[1]);
    Vector6d e;
    e.head<3>() = q_m_conj_ * (t - t_m_);
    e.tail<3>() = internal::LogQuaternion<double>(q_m_conj_ * q);
    Eigen::Map<Vector6d>{residuals} = sqrt_information_ * e;
    if (!jacobians) return true;
    if (jacobians[0]) {
      Eigen::Map<RowMajor63>{jacobians[0]} =
          sqrt_information_.leftCols<3>() * q_m_conj_.toRotationMatrix();
    }
    if (jacobians[1]) {
      const Eigen::Matrix3d d_phi =
          2.0 * RightJacobianInverse(e.tail<3>()) * q.toRotationMatrix().transpose();
      WriteQuaternionJacobian(sqrt_information_.rightCols<3>() * d_phi, x[1], jacobians[1]);
    }
    return true;
  }

 private:
  Eigen::Vector3d t_m_;
  Eigen::Quaterniond q_m_conj_;
  Matrix6d sqrt_information_;
};

/// Relative motion: r = S [R_m^T (R_i^T (t_j - t_i) - t_m); Log(R_m^T R_i^T R_j)].
class RelativePoseCost final : public ceres::SizedCostFunction<6, 3, 4, 3, 4> {
 public:
  RelativePoseCost(const Pose& measured_ij, const Matrix6d& sqrt_information)
      : t_m_(measured_ij.translation()),
        q_m_conj_(measured_ij.rotation().normalized().conjugate()),
        sqrt_information_(sqrt_information) {}

  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::Vector3d> t_i(x[0]), t_j(x[2]);
    const Eigen::Map<const Eigen::Quaterniond> q_i(x[1]), q_j(x[3]);
    const Eigen::Vector3d d = t_j - t_i;
    const Eigen::Quaterniond q_i_conj = q_i.conjugate();
    Vector6d e;
    e.head<3>() = q_m_conj_ * (q_i_conj * d - t_m_);
    e.tail<3>() = internal::LogQuaternion<double>(q_m_conj_ * (q_i_conj * q_j));
    Eigen::Map<Vector6d>{residuals} = sqrt_information_ * e;
    if (!jacobians) return true;
    const Eigen::Matrix3d RmT_RiT = (q_m_conj_ * q_i_conj).toRotationMatrix();
    const auto S_t = sqrt_information_.leftCols<3>();
    const auto S_r = sqrt_information_.rightCols<3>();
    if (jacobians[0]) Eigen::Map<RowMajor63>{jacobians[0]} = -S_t * RmT_RiT;
    if (jacobians[2]) Eigen::Map<RowMajor63>{jacobians[2]} = S_t * RmT_RiT;
    if (jacobians[1] || jacobians[3]) {
      const Eigen::Matrix3d d_phi_j =
          2.0 * RightJacobianInverse(e.tail<3>()) * q_j.toRotationMatrix().transpose();
      if (jacobians[1]) {
        const Eigen::Matrix<double, 6, 3> tangent = 2.0 * S_t * RmT_RiT * Hat(d) - S_r * d_phi_j;
        WriteQuaternionJacobian(tangent, x[1], jacobians[1]);
      }
      if (jacobians[3]) WriteQuaternionJacobian(S_r * d_phi_j, x[3], jacobians[3]);
    }
    return true;
  }

 private:
  Eigen::Vector3d t_m_;
  Eigen::Quaterniond q_m_conj_;
  Matrix6d sqrt_information_;
};

/// Position: r = S (t - t_m).
class PositionCost final : public ceres::SizedCostFunction<3, 3> {
 public:
  PositionCost(const Eigen::Vector3d& measured, const Eigen::Matrix3d& sqrt_information)
      : t_m_(measured), sqrt_information_(sqrt_information) {}

  bool Evaluate(double const* const* x, double* residuals, double** jacobians) const override {
    const Eigen::Map<const Eigen::Vector3d> t(x[0]);
    Eigen::Map<Eigen::Vector3d>{residuals} = sqrt_information_ * (t - t_m_);
    if (jacobians && jacobians[0]) Eigen::Map<RowMajor33>{jacobians[0]} = sqrt_information_;
    return true;
  }

 private:
  Eigen::Vector3d t_m_;
  Eigen::Matrix3d sqrt_information_;
};

}  // namespace

Matrix6d SqrtInformation(const Matrix6d& information) { return SqrtOfPsd<6>(information); }
Eigen::Matrix3d SqrtInformation3(const Eigen::Matrix3d& information) {
  return SqrtOfPsd<3>(information);
}

Eigen::Matrix3d RightJacobianInverse(const Eigen::Vector3d& phi) {
  const double theta2 = phi.squaredNorm();
  const Eigen::Matrix3d W = Hat(phi);
  if (theta2 < 1e-10) return Eigen::Matrix3d::Identity() + 0.5 * W + (1.0 / 12.0) * W * W;
  const double theta = std::sqrt(theta2);
  // (1 + cos t) / sin t = cot(t / 2), written so that t = pi is finite.
  const double c = 1.0 / theta2 - std::cos(0.5 * theta) / (2.0 * theta * std::sin(0.5 * theta));
  return Eigen::Matrix3d::Identity() + 0.5 * W + c * W * W;
}

std::unique_ptr<ceres::CostFunction> PoseFactor::Create(const Pose& measured,
                                                        const Matrix6d& information) {
  return std::make_unique<PoseCost>(measured, SqrtInformation(information));
}

std::unique_ptr<ceres::CostFunction> RelativePoseFactor::Create(const Pose& measured_ij,
                                                                const Matrix6d& covariance) {
  return std::make_unique<RelativePoseCost>(measured_ij, SqrtInformation(linalg::Inverse(covariance)));
}

std::unique_ptr<ceres::CostFunction> PositionFactor::Create(const Eigen::Vector3d& measured,
                                                            const Eigen::Matrix3d& information) {
  return std::make_unique<PositionCost>(measured, SqrtInformation3(information));
}

Matrix6d CeresTangentToBodyCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& tangent) {
  const Matrix6d J = TangentToBody(q_MB);
  return J * tangent * J.transpose();
}

Matrix6d BodyToCeresTangentCovariance(const Eigen::Quaterniond& q_MB, const Matrix6d& body) {
  const Matrix6d J_inv = TangentToBody(q_MB).inverse();
  return J_inv * body * J_inv.transpose();
}

}  // namespace mozard::server
