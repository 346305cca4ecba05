#include "mozard/core/console_log.h"

#include <mutex>
#include <regex>
#include <set>
#include <vector>

#include <spdlog/sinks/base_sink.h>
#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/spdlog.h>

namespace mozard::cli {

std::string MessageKind(const std::string& text) {
  std::string out;
  int depth = 0;
  for (char c : text) {
    if (c == '(') {
      ++depth;
    } else if (c == ')' && depth > 0) {
      --depth;
    } else if (depth == 0) {
      out += c;
    }
  }
  // A number not inside a name ("s2", "P_min" stay).
  static const std::regex number(R"((^|[^A-Za-z0-9_.])-?[0-9]+(\.[0-9]+)?)");
  out = std::regex_replace(out, number, "$1#");
  static const std::regex blanks(R"(\s+)");
  out = std::regex_replace(out, blanks, " ");
  while (!out.empty() && (out.back() == ' ' || out.back() == ':' || out.back() == ',')) out.pop_back();
  while (!out.empty() && out.front() == ' ') out.erase(out.begin());
  return out;
}

/// The console sink: prints through the Progress (above its live block); a warning whose kind
/// was shown before is only counted.
class ProgressSink final : public spdlog::sinks::base_sink<std::mutex> {
 public:
  ProgressSink(Progress* progress, bool drop_repeats) : progress_(progress), drop_repeats_(drop_repeats) {}
  long repeated() {
    std::lock_guard<std::mutex> lock(mutex_);
    return repeated_;
  }

 protected:
  void sink_it_(const spdlog::details::log_msg& msg) override {
    if (drop_repeats_ && msg.level == spdlog::level::warn) {
      const std::string kind = MessageKind(std::string(msg.payload.data(), msg.payload.size()));
      if (!kinds_.insert(kind).second) {
        ++repeated_;
        return;
      }
    }
    spdlog::memory_buf_t line;
    formatter_->format(msg, line);
    std::string text(line.data(), line.size());
    while (!text.empty() && text.back() == '\n') text.pop_back();
    progress_->Print(text);
  }
  void flush_() override {}

 private:
  Progress* progress_;
  const bool drop_repeats_;
  std::set<std::string> kinds_;
  long repeated_ = 0;
};

bool ScopedConsoleLog::Open(const std::string& path, bool verbose, Progress* console, std::string* error) {
  std::vector<spdlog::sink_ptr> sinks;
  if (!path.empty()) {
    try {
      sinks.push_back(std::make_shared<spdlog::sinks::basic_file_sink_mt>(path, /*truncate=*/true));
    } catch (const spdlog::spdlog_ex& e) {
      if (error) *error = path + ": cannot open the log file: " + e.what();
      return false;
    }
    sinks.back()->set_level(spdlog::level::info);
  }
  console_ = std::make_shared<ProgressSink>(console, /*drop_repeats=*/!verbose);
  console_->set_level(verbose ? spdlog::level::info : spdlog::level::warn);
  console_->set_pattern("%^%l%$: %v");
  if (logger_) spdlog::set_default_logger(previous_);
  previous_ = spdlog::default_logger();
  sinks.push_back(console_);
  logger_ = std::make_shared<spdlog::logger>("mozard", sinks.begin(), sinks.end());
  logger_->set_level(spdlog::level::info);
  logger_->flush_on(spdlog::level::warn);
  spdlog::set_default_logger(logger_);
  return true;
}

long ScopedConsoleLog::repeated_warnings() const { return console_ ? console_->repeated() : 0; }

ScopedConsoleLog::~ScopedConsoleLog() {
  if (!logger_) return;
  logger_->flush();
  spdlog::set_default_logger(previous_);
}

}  // namespace mozard::cli
