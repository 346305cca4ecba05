#pragma once
/// \file Where the logs of a long command (`mozard demo`, `replay`, `sim`, `feed`, `mozard-map
/// add-session`) go while it runs: every line (info and up: the localizer's state changes, the
/// map builds, the runs' results) into a log file (the demo's output folder, `--log FILE`); on
/// the console only warnings and errors (with `verbose`: info too), printed through
/// the Progress so that they do not tear its live block. A warning of a kind already shown (the
/// same text up to its numbers: "cannot initialize: heading from motion: 4 fixes over 0.0 m ..."
/// at the start of every run) is not repeated on the console, only counted (with `verbose`
/// every line is shown); the file has all.

#include <memory>
#include <string>

#include "mozard/core/progress.h"

namespace spdlog {
class logger;
}

namespace mozard::cli {

/// `text` without its numbers (each replaced by '#') and without parenthesized details, with
/// runs of blanks as one space: messages of one kind compare equal.
std::string MessageKind(const std::string& text);

class ProgressSink;

/// Makes spdlog's default logger write to `path` (created or truncated) and to `console`, until
/// destroyed: then the previous default logger is back and the file is flushed and closed.
class ScopedConsoleLog {
 public:
  ScopedConsoleLog() = default;
  ~ScopedConsoleLog();
  ScopedConsoleLog(const ScopedConsoleLog&) = delete;
  ScopedConsoleLog& operator=(const ScopedConsoleLog&) = delete;

  /// False with a message when the file cannot be opened; `path` empty: no file. `console` must
  /// outlive this object.
  bool Open(const std::string& path, bool verbose, Progress* console, std::string* error);

  /// Warnings kept off the console as repeats of a kind already shown.
  long repeated_warnings() const;

 private:
  std::shared_ptr<spdlog::logger> previous_, logger_;
  std::shared_ptr<ProgressSink> console_;
};

}  // namespace mozard::cli
