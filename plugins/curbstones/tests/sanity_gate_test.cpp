// The innovation gate of the sanity check: a well-scored alignment that jumps the pose by many
// sigmas of the prior (a moved curb, a parked car's edge) is rejected; a plausible one passes.
#include <gtest/gtest.h>

#include "mozard/curbstones/sanity_check.h"

namespace mozard::curbstones {
namespace {

Matrix6d LateralAndYawInformation() {
  Matrix6d info = Matrix6d::Zero();  // a straight curb: y and yaw observed, x not
  info(1, 1) = 1.0 / (0.02 * 0.02);
  info(5, 5) = 1.0 / (0.002 * 0.002);
  return info;
}

TEST(SanityGate, RejectsALateralJumpFarOutsideTheConfidentPrior) {
  SanityCheck check;
  Matrix6d prior = Matrix6d::Identity() * 1e-4;  // sigma 1 cm: a confident graph
  PlanarCorrection c;
  c.y = 0.76;  // the moved curb of the simulator's construction site
  double m2 = 0;
  std::string reason;
  EXPECT_FALSE(check.CheckConsistency(c, prior, LateralAndYawInformation(), &m2, &reason));
  EXPECT_GT(m2, 13.82);
  EXPECT_NE(reason.find("disagrees with the prior"), std::string::npos) << reason;
  EXPECT_NE(reason.find("(2 dof)"), std::string::npos) << reason;
}

TEST(SanityGate, AcceptsCorrectionsWithinThePriorAndIgnoresUnobservedDirections) {
  SanityCheck check;
  Matrix6d prior = Matrix6d::Identity() * 1e-4;
  PlanarCorrection c;
  c.y = 0.2;   // within the 0.15 m floor's 99.9 % bound
  c.x = 5.0;   // along the road: not observed, must not count
  double m2 = 0;
  std::string reason;
  EXPECT_TRUE(check.CheckConsistency(c, prior, LateralAndYawInformation(), &m2, &reason)) << reason;
  // After dead reckoning the prior is wide: a 1.5 m correction is plausible.
  Matrix6d wide = Matrix6d::Identity() * 1e-4;
  wide(1, 1) = 0.8 * 0.8;
  c = PlanarCorrection();
  c.y = 1.5;
  EXPECT_TRUE(check.CheckConsistency(c, wide, LateralAndYawInformation(), &m2, &reason)) << reason;
}

TEST(SanityGate, CanBeSwitchedOff) {
  SanityCheckOptions o;
  o.innovation_gate = false;
  SanityCheck check(o);
  PlanarCorrection c;
  c.y = 1.9;
  double m2 = 1;
  std::string reason;
  EXPECT_TRUE(check.CheckConsistency(c, Matrix6d::Identity() * 1e-6, LateralAndYawInformation(), &m2, &reason));
  EXPECT_EQ(m2, 0.0);
}

}  // namespace
}  // namespace mozard::curbstones
