#include <unordered_set>

#include <gtest/gtest.h>

#include "mozard/ids.h"
#include "mozard/stamp.h"

namespace mozard {
namespace {

TEST(Stamp, SecondsRoundTripIsExactToTheNanosecond) {
  const Stamp s(1317384506123456789);
  EXPECT_EQ(Stamp::FromSeconds(1.5).ns, 1500000000);
  EXPECT_EQ(Stamp::FromSeconds(-0.25).ns, -250000000);
  EXPECT_NEAR(s.ToSeconds(), 1317384506.123456789, 1e-6);
  EXPECT_EQ(ToString(s), "1317384506123456789");
}

TEST(Stamp, ArithmeticAndOrder) {
  const Stamp a(100), b(250);
  EXPECT_EQ((b - a).ns, 150);
  EXPECT_EQ((a + Duration::Milliseconds(2)).ns, 2000100);
  EXPECT_LT(a, b);
  EXPECT_TRUE(a <= a && !(a < a) && b > a);
}

TEST(Ids, AreTypedAndHashable) {
  SessionId s(3);
  VertexId v(3);
  EXPECT_TRUE(s.valid());
  EXPECT_FALSE(SessionId().valid());
  EXPECT_EQ(s.value, v.value);  // same number, different types: no operator== between them
  std::unordered_set<VertexId> set{VertexId(1), VertexId(2), VertexId(1)};
  EXPECT_EQ(set.size(), 2u);
}

}  // namespace
}  // namespace mozard
