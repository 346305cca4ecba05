// `mozard eval`: the paper's metrics for an estimated trajectory against a reference.
#include <fstream>
#include <iostream>
#include <memory>

#include "mozard/core/command.h"
#include "mozard/core/session.h"
#include "mozard/eval/evaluation.h"

namespace {

struct EvalArgs {
  std::string estimate, reference, frames, json;
  mozard::eval::EvalOptions options;
};

int RunEval(const EvalArgs& args) {
  using namespace mozard;
  std::string error;
  if (!args.options.IsValid(&error)) {
    std::cerr << "mozard eval: " << error << "\n";
    return cli::kExitUsage;
  }
  std::vector<session::StampedPose> estimate, reference;
  if (!session::ReadTum(args.estimate, &estimate, &error) ||
      !session::ReadTum(args.reference, &reference, &error)) {
    std::cerr << "mozard eval: " << error << "\n";
    return cli::kExitBadInput;
  }
  std::vector<eval::FrameStatus> frames;
  if (!args.frames.empty() && !eval::ReadFramesJsonl(args.frames, &frames, &error)) {
    std::cerr << "mozard eval: " << error << "\n";
    return cli::kExitBadInput;
  }
  eval::EvalResult result;
  if (!eval::Evaluate(estimate, reference, args.frames.empty() ? nullptr : &frames, args.options,
                      &result, &error)) {
    std::cerr << "mozard eval: " << error << "\n";
    return cli::kExitBadInput;
  }
  std::cout << result.FullReport();
  if (!args.json.empty()) {
    std::ofstream out(args.json);
    out << result.ToJson() << "\n";
    if (!out) {
      std::cerr << "mozard eval: " << args.json << ": cannot write\n";
      return cli::kExitFailed;
    }
  }
  return cli::kExitOk;
}

}  // namespace

MOZARD_COMMAND(eval, "Recall, planar/lateral/orientation error, ATE and RPE of a trajectory", [](CLI::App& app) {
  auto args = std::make_shared<EvalArgs>();
  app.add_option("--estimate", args->estimate, "Estimated trajectory (TUM)")->required();
  app.add_option("--reference", args->reference, "Reference trajectory (TUM), e.g. ground_truth.tum")->required();
  app.add_option("--frames", args->frames, "FRAMES.jsonl: per-frame {\"stamp\": ns, \"localized\": bool}");
  app.add_option("--json", args->json, "Write the result as JSON here");
  app.add_option("--tolerance", args->options.max_time_difference_s, "Stamp association tolerance [s] (0.01)");
  app.add_option("--interpolate", args->options.interpolate_max_gap_s,
                 "Interpolate the reference between poses at most this far apart [s] (0: off)");
  CLI::Option* hold = app.add_option(
      "--hold", args->options.max_frame_hold_s,
      "How long a successful frame localizes at most [s] (0.15, or 1.5 frame periods up to 0.5 s when longer; "
      "given alone: this fixed hold)");
  CLI::Option* periods = app.add_option("--hold-periods", args->options.hold_frame_periods,
                                        "The hold in median frame periods, up to 0.5 s (1.5; 0: --hold alone)");
  app.add_option("--rpe-distance", args->options.rpe_distance_m, "RPE distance [m] (10)");
  return [=]() {  // [=]: a capture list with a comma would split the macro's arguments
    if (hold->count() > 0 && periods->count() == 0) args->options.hold_frame_periods = 0;
    return RunEval(*args);
  };
});
