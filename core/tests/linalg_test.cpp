#include "mozard/core/linalg.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace mozard::linalg {
namespace {

Eigen::Matrix<double, 6, 6> Spd6() {
  Eigen::Matrix<double, 6, 6> m;
  for (int r = 0; r < 6; ++r)
    for (int c = 0; c < 6; ++c) m(r, c) = std::sin(1.0 + r * 6 + c);
  return m * m.transpose() + 0.5 * Eigen::Matrix<double, 6, 6>::Identity();
}

TEST(Linalg, SymmetricEigenReconstructsTheMatrixWithAscendingValues) {
  const Eigen::Matrix<double, 6, 6> a = Spd6();
  const SymmetricEigen<6> e = EigenSymmetric(a);
  ASSERT_TRUE(e.ok);
  for (int i = 1; i < 6; ++i) EXPECT_LE(e.values(i - 1), e.values(i));
  EXPECT_LT((e.vectors * e.values.asDiagonal() * e.vectors.transpose() - a).norm(), 1e-9 * a.norm());
  EXPECT_LT((e.vectors.transpose() * e.vectors - Eigen::Matrix<double, 6, 6>::Identity()).norm(), 1e-12);
  EXPECT_LT((EigenvaluesSymmetric(a) - e.values).norm(), 1e-9);

  Eigen::Matrix2d b;
  b << 4, 1, 1, 2;  // eigenvalues 3 -+ sqrt(2)
  const SymmetricEigen<2> e2 = EigenSymmetric(b);
  EXPECT_NEAR(e2.values(0), 3 - std::sqrt(2.0), 1e-12);
  EXPECT_NEAR(e2.values(1), 3 + std::sqrt(2.0), 1e-12);
  EXPECT_LT((b * e2.vectors.col(1) - e2.values(1) * e2.vectors.col(1)).norm(), 1e-12);
  EXPECT_NEAR(EigenvaluesSymmetric(b)(1), e2.values(1), 1e-12);

  const Eigen::Matrix3d c = Eigen::Vector3d(3, 1, 2).asDiagonal();
  const SymmetricEigen<3> e3 = EigenSymmetric(c);
  EXPECT_NEAR(e3.values(0), 1, 1e-12);
  EXPECT_NEAR(std::abs(e3.vectors(1, 0)), 1, 1e-12);  // the eigenvector of 1 is the y axis
}

TEST(Linalg, NonFiniteInputIsReportedNotConverged) {
  Eigen::Matrix3d a = Eigen::Matrix3d::Identity();
  a(1, 0) = a(0, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(EigenSymmetric(a).ok);
}

TEST(Linalg, PositiveDefinitenessAndInverse) {
  const Eigen::Matrix<double, 6, 6> a = Spd6();
  EXPECT_TRUE(IsPositiveDefinite(a));
  Eigen::Matrix<double, 6, 6> indefinite = a;
  indefinite(3, 3) = -1;
  EXPECT_FALSE(IsPositiveDefinite(indefinite));
  EXPECT_LT((Inverse(a) * a - Eigen::Matrix<double, 6, 6>::Identity()).norm(), 1e-9);
}

TEST(Linalg, NearestRotationRestoresAPerturbedRotation) {
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  Eigen::Matrix3d m = r;
  m(0, 1) += 3e-7, m(2, 0) -= 2e-7, m(1, 1) *= 1.0 + 4e-7;  // as read with 7 digits
  const Eigen::Matrix3d n = NearestRotation(m);
  EXPECT_LT((n.transpose() * n - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_NEAR(n.determinant(), 1.0, 1e-12);
  EXPECT_LT((n - r).norm(), 1e-6);
  EXPECT_LT((NearestRotation(r) - r).norm(), 1e-12);
  // The polar factor of a stretched rotation is the rotation.
  EXPECT_LT((NearestRotation(r * Eigen::Vector3d(2, 3, 0.5).asDiagonal()) - r).norm(), 1e-9);
}

TEST(Linalg, RotationBetweenTakesOneDirectionToTheOther) {
  const Eigen::Vector3d from(0, 0, 1), to = Eigen::Vector3d(0.1, -0.2, 1).normalized();
  EXPECT_LT((RotationBetween(from, to) * from - to).norm(), 1e-12);
  EXPECT_LT((RotationBetween(from, 3.0 * from) * from - from).norm(), 1e-12);  // the same direction: identity
  const Eigen::Quaterniond half = RotationBetween(from, -from);                 // opposite: a half turn
  EXPECT_LT((half * from + from).norm(), 1e-9);
}

}  // namespace
}  // namespace mozard::linalg
