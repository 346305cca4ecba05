#pragma once
/// \file The progress of a long job on the console (`mozard demo`, `mozard sim`, `mozard replay`,
/// `mozard feed`, `mozard-map add-session`).
///
/// On a terminal (ProgressOptions::live) one status block is redrawn in place at most every
/// `redraw_s`: the stage, runs done / total, the current runs with the share of their drive done,
/// the elapsed and the estimated time left. Finished runs and messages (log warnings) are printed
/// above the block and stay. Without a terminal (CI, pipes) nothing is redrawn: one line per
/// finished stage and one per finished run.
///
///   cli::Progress progress(std::cout, cli::ConsoleProgressOptions("mozard demo"));
///   progress.SetTotal(14);
///   progress.Stage("localization", "map (s1)");
///   const int id = progress.Begin("MOZARD (s1) on s2");
///   progress.Advance(id, 0.5);                       // from the replay's frame callback
///   progress.End(id, "MOZARD (s1) on s2: recall 99.5 %");
///   progress.Close();                                // erases the block
///
/// All members are thread-safe.

#include <chrono>
#include <condition_variable>
#include <map>
#include <mutex>
#include <ostream>
#include <string>
#include <thread>

namespace mozard::cli {

struct ProgressOptions {
  bool live = false;      ///< redraw a status block in place (the stream is a terminal)
  double redraw_s = 0.25; ///< at most one redraw per this time [s]
  int width = 100;        ///< terminal columns: longer lines of the block are cut (no wrap)
  std::string title = "mozard demo";  ///< the block's first word
  std::string unit = "runs";          ///< what SetTotal counts ("runs", "sessions", ...)
};

/// Options for the console (file descriptor `fd`: 1 standard output, 2 standard error): live when
/// it is a terminal that can move the cursor (not TERM=dumb), as wide as the terminal; line mode
/// otherwise (CI, pipes, files).
ProgressOptions ConsoleProgressOptions(const std::string& title, const std::string& unit = "runs", int fd = 1);

class Progress {
 public:
  Progress(std::ostream& out, ProgressOptions options);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  /// Runs of the whole job (for "done / total" and the time left).
  void SetTotal(int runs);
  /// A new stage ("simulation", "mapping", "localization", ...); `detail` says of what. Without
  /// a terminal, the end of the previous stage is printed as one line with its duration.
  void Stage(const std::string& name, const std::string& detail = "");
  /// A run starts; returns its id for Advance and End.
  int Begin(const std::string& label);
  /// Share of the run done, in [0, 1] (cheap: may be called at every frame).
  void Advance(int id, double share);
  /// The run is done; `line` (its result) is printed and stays.
  void End(int id, const std::string& line);
  /// A line printed above the block (a log message).
  void Print(const std::string& line);
  /// Ends the last stage and erases the block; later calls print plain lines. Idempotent.
  void Close();

  /// "1:05" / "12:40" / "1:02:03" for a duration [s].
  static std::string Clock(double seconds);

 private:
  using Clock_ = std::chrono::steady_clock;
  struct Active {
    std::string label;
    double share = 0;
    Clock_::time_point started;
  };

  std::string Block() const;  ///< the status block's lines (mutex held)
  void Erase();               ///< moves up over the drawn block and clears it (mutex held)
  void Draw();                ///< (mutex held)
  void EndStage();            ///< (mutex held)
  void RedrawLoop();
  double Seconds(Clock_::time_point since) const;

  std::ostream& out_;
  const ProgressOptions options_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::thread redraw_;
  bool closed_ = false;
  int drawn_lines_ = 0;
  int total_ = 0, done_ = 0, next_id_ = 0;
  std::map<int, Active> active_;
  std::string stage_, stage_detail_;
  Clock_::time_point start_, stage_start_;
  bool work_started_ = false;
  Clock_::time_point work_start_;  ///< the first Begin: the time left is estimated from here
};

}  // namespace mozard::cli
