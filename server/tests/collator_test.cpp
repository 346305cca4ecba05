#include "mozard/server/collator.h"

#include <gtest/gtest.h>

namespace mozard::server {
namespace {

using plugin::MeasurementType;

SensorData Odo(double t) {
  WheelOdometry o;
  o.stamp = Stamp::FromSeconds(t);
  return SensorData::From(o);
}
SensorData Fix(double t) {
  GnssFix f;
  f.stamp = Stamp::FromSeconds(t);
  return SensorData::From(f);
}
SensorData Camera(double t, const std::string& name) {
  CameraFrame f;
  f.stamp = Stamp::FromSeconds(t);
  f.camera = name;
  return SensorData::From(f);
}

/// Stamps in milliseconds, exactly.
std::vector<double> Stamps(const std::vector<SensorData>& v) {
  std::vector<double> s;
  for (const auto& d : v) s.push_back(static_cast<double>(d.stamp.ns / 1000000) / 1000.0);
  return s;
}

TEST(Collator, ReordersWithinTheDelayAndHoldsTheRest) {
  CollatorOptions o;
  o.max_delay_s = 0.1;
  Collator c(o);
  std::vector<SensorData> out;
  for (double t : {0.00, 0.02, 0.01, 0.05, 0.03, 0.20}) {
    ASSERT_TRUE(c.Push(Odo(t)));
    for (auto& d : c.Pop()) out.push_back(std::move(d));
  }
  // 0.20 arrived: everything up to 0.10 is released, in order; 0.20 is held.
  EXPECT_EQ(Stamps(out), (std::vector<double>{0.00, 0.01, 0.02, 0.03, 0.05}));
  EXPECT_EQ(c.queued(), 1u);
  const auto rest = c.Flush();
  EXPECT_EQ(Stamps(rest), (std::vector<double>{0.20}));
  EXPECT_EQ(c.stats().late, 0);
}

TEST(Collator, ArrivalsAfterTheReleasedStampAreInTime) {
  CollatorOptions o;
  o.max_delay_s = 0.05;
  Collator c(o);
  c.Push(Odo(0.0));
  c.Push(Odo(1.0));
  EXPECT_EQ(Stamps(c.Pop()), (std::vector<double>{0.0}));
  EXPECT_TRUE(c.Push(Fix(0.5)));  // older than the newest (1.0), newer than the released 0.0
  EXPECT_EQ(c.stats().late, 0);
  EXPECT_EQ(Stamps(c.Flush()), (std::vector<double>{0.5, 1.0}));
}

TEST(Collator, ArrivalsOlderThanTheReleasedStampAreLate) {
  CollatorOptions o;
  o.max_delay_s = 0.05;
  Collator c(o);
  c.Push(Odo(0.0));
  c.Push(Odo(0.5));
  c.Push(Odo(1.0));
  EXPECT_EQ(Stamps(c.Pop()), (std::vector<double>{0.0, 0.5}));
  EXPECT_FALSE(c.Push(Fix(0.3)));
  EXPECT_EQ(c.stats().late, 1);
  EXPECT_EQ(c.stats().late_by_stream.at("gnss"), 1);
  EXPECT_NEAR(c.stats().max_lateness.ToSeconds(), 0.2, 1e-9);
  EXPECT_TRUE(c.Push(Fix(0.7)));  // newer than released: fine
  EXPECT_EQ(Stamps(c.Flush()), (std::vector<double>{0.7, 1.0}));
}

TEST(Collator, DuplicatesAreDroppedAndCounted) {
  Collator c;
  EXPECT_TRUE(c.Push(Fix(1.0)));
  EXPECT_FALSE(c.Push(Fix(1.0)));  // queued duplicate
  EXPECT_TRUE(c.Push(Odo(1.0)));   // another stream at the same stamp is not a duplicate
  EXPECT_EQ(c.Flush().size(), 2u);
  EXPECT_FALSE(c.Push(Fix(1.0)));  // released duplicate
  EXPECT_EQ(c.stats().duplicate, 2);
  EXPECT_EQ(c.stats().duplicate_by_stream.at("gnss"), 2);
}

TEST(Collator, OdometryComesFirstAtEqualStamps) {
  Collator c;
  c.Push(Fix(1.0));
  c.Push(Odo(1.0));
  const auto out = c.Flush();
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[0].type, MeasurementType::kWheelOdometry);
  EXPECT_EQ(out[1].type, MeasurementType::kGnss);
}

TEST(Collator, CameraFramesOfOneStampAreGrouped) {
  CollatorOptions o;
  o.max_delay_s = 0.1;
  Collator c(o);
  c.Push(Camera(1.0, "front"));
  c.Push(Camera(1.0, "left"));
  EXPECT_FALSE(c.Push(Camera(1.0, "left")));  // duplicate camera
  c.Push(Camera(1.1, "front"));
  c.Push(Odo(2.0));
  const auto out = c.Pop();
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[0].camera_frames.size(), 2u);
  EXPECT_EQ(out[1].camera_frames.size(), 1u);
  const auto view = out[0].View();
  ASSERT_NE(view.camera_frames, nullptr);
  EXPECT_EQ(view.camera_frames->at(1).camera, "left");
  // A camera of an already released stamp cannot join its group any more: late.
  EXPECT_FALSE(c.Push(Camera(1.1, "left")));
  EXPECT_EQ(c.stats().late, 1);
}

TEST(Collator, OptionsAreValidated) {
  CollatorOptions o;
  std::string error;
  o.max_delay_s = -1;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_EQ(error.rfind("max_delay_s:", 0), 0u);
}

}  // namespace
}  // namespace mozard::server
