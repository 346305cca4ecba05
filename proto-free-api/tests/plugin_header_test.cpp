#include "mozard/plugin.h"

#include <gtest/gtest.h>

namespace {

class EchoPlugin : public mozard::plugin::ModalityPlugin {
 public:
  std::string name() const override { return "echo"; }
  std::vector<mozard::plugin::MeasurementType> consumes() const override {
    return {mozard::plugin::MeasurementType::kGnss};
  }
  std::vector<mozard::plugin::LayerRequest> map_layers() const override { return {}; }
  bool Configure(mozard::config::Section&, std::string*) override { return true; }
  bool SetRig(const mozard::SensorRig&, std::string*) override { return true; }
  mozard::plugin::FrameResult Process(const mozard::plugin::Measurement& m,
                                      const mozard::plugin::Prior&,
                                      const mozard::plugin::MapAccess&) override {
    mozard::plugin::FrameResult r;
    r.accepted = m.gnss != nullptr;
    r.reason = "echo";
    r.stats["n"] = 1;
    return r;
  }
};

}  // namespace

MOZARD_PLUGIN(EchoPlugin, echo)

TEST(PluginHeader, DescriptorCarriesVersionsAndFingerprint) {
  const auto* d = mozard_plugin_descriptor_echo();
  EXPECT_EQ(d->abi_version, mozard::plugin::kAbiVersion);
  EXPECT_EQ(d->api_version, mozard::plugin::kApiVersion);
  EXPECT_STREQ(d->name, "echo");
  const std::string fp = d->fingerprint;
  EXPECT_NE(fp.find("compiler="), std::string::npos);
  EXPECT_NE(fp.find(";eigen=3.4"), std::string::npos) << fp;
  EXPECT_NE(fp.find(";eigen_max_align="), std::string::npos) << fp;
  mozard::plugin::ModalityPlugin* p = d->create();
  EXPECT_EQ(p->name(), "echo");
  mozard::GnssFix fix;
  mozard::plugin::Measurement m;
  m.type = mozard::plugin::MeasurementType::kGnss;
  m.gnss = &fix;
  struct NoMap : mozard::plugin::MapAccess {
    std::vector<mozard::MapVertex> Vertices(const mozard::Disc&) const override { return {}; }
    std::vector<mozard::CurbSpline> CurbSplines(const mozard::Disc&) const override { return {}; }
    std::vector<mozard::CurbPoints> CurbPointSets(const mozard::Disc&) const override { return {}; }
    std::vector<mozard::VisualLandmark> Landmarks(const mozard::Disc&) const override { return {}; }
    std::vector<mozard::GenericElement> Generic(const std::string&, const mozard::Disc&) const override {
      return {};
    }
    bool GetGeoReference(mozard::GeoReference*) const override { return false; }
  } map;
  const auto r = p->Process(m, {}, map);
  EXPECT_EQ(r.BriefReport().substr(0, 15), "accepted (echo)");
  d->destroy(p);
  EXPECT_STREQ(mozard::plugin::ToString(mozard::plugin::MeasurementType::kCurbs), "curbs");
}
