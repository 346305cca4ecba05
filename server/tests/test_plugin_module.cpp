// A shared plugin that is deliberately incompatible with the host, for the loader tests:
// MOZARD_TEST_BREAK_FINGERPRINT: built "with another Eigen"; MOZARD_TEST_BREAK_ABI: ABI version + 1;
// MOZARD_TEST_BREAK_NOENTRY: no mozard_plugin_descriptor symbol at all.
#include "mozard/plugin.h"

namespace {

class Broken : public mozard::plugin::ModalityPlugin {
 public:
  std::string name() const override { return "broken"; }
  std::vector<mozard::plugin::MeasurementType> consumes() const override { return {}; }
  std::vector<mozard::plugin::LayerRequest> map_layers() const override { return {}; }
  bool Configure(mozard::config::Section&, std::string*) override { return true; }
  bool SetRig(const mozard::SensorRig&, std::string*) override { return true; }
  mozard::plugin::FrameResult Process(const mozard::plugin::Measurement&,
                                      const mozard::plugin::Prior&,
                                      const mozard::plugin::MapAccess&) override {
    return {};
  }
};

}  // namespace

#ifndef MOZARD_TEST_BREAK_NOENTRY
#ifdef MOZARD_TEST_BREAK_FINGERPRINT
#define TEST_FINGERPRINT "compiler=" __VERSION__ ";eigen=3.3.9;eigen_max_align=16;ceres=" MOZARD_CERES_VERSION_STRING
#else
#define TEST_FINGERPRINT MOZARD_BUILD_FINGERPRINT
#endif
#ifdef MOZARD_TEST_BREAK_ABI
#define TEST_ABI (mozard::plugin::kAbiVersion + 1)
#else
#define TEST_ABI mozard::plugin::kAbiVersion
#endif
extern "C" __attribute__((visibility("default"))) const mozard::plugin::PluginDescriptor*
mozard_plugin_descriptor() {
  static const mozard::plugin::PluginDescriptor d = {
      TEST_ABI, mozard::plugin::kApiVersion, "broken", TEST_FINGERPRINT,
      []() -> mozard::plugin::ModalityPlugin* { return new Broken(); },
      [](mozard::plugin::ModalityPlugin* p) { delete p; }};
  return &d;
}
#else
extern "C" __attribute__((visibility("default"))) int not_a_plugin() { return 0; }
#endif
