#include "mozard/core/progress.h"

#include <sys/ioctl.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>
#include <vector>

namespace mozard::cli {
namespace {

// ANSI: to the start of the line n lines up; clear from the cursor to the end of the screen.
std::string CursorUp(int lines) { return "\033[" + std::to_string(lines) + "F"; }
constexpr const char* kClearToEnd = "\033[J";

std::string Bar(double share, int width) {
  const int full = static_cast<int>(std::lround(std::clamp(share, 0.0, 1.0) * width));
  return "[" + std::string(full, '#') + std::string(width - full, '.') + "]";
}

std::string Cut(const std::string& line, int width) {
  const std::size_t w = static_cast<std::size_t>(std::max(10, width - 1));
  return line.size() <= w ? line : line.substr(0, w - 3) + "...";
}

}  // namespace

ProgressOptions ConsoleProgressOptions(const std::string& title, const std::string& unit, int fd) {
  ProgressOptions p;
  p.title = title;
  p.unit = unit;
  const char* term = std::getenv("TERM");
  p.live = isatty(fd) != 0 && !(term && std::strcmp(term, "dumb") == 0);
  winsize size{};
  if (p.live && ioctl(fd, TIOCGWINSZ, &size) == 0 && size.ws_col > 0) p.width = size.ws_col;
  return p;
}

Progress::Progress(std::ostream& out, ProgressOptions options)
    : out_(out), options_(options), start_(Clock_::now()), stage_start_(start_) {
  if (options_.live) redraw_ = std::thread([this] { RedrawLoop(); });
}

Progress::~Progress() { Close(); }

std::string Progress::Clock(double seconds) {
  const long s = std::max(0L, std::lround(seconds));
  char buf[32];
  if (s >= 3600)
    std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", s / 3600, s / 60 % 60, s % 60);
  else
    std::snprintf(buf, sizeof(buf), "%ld:%02ld", s / 60, s % 60);
  return buf;
}

double Progress::Seconds(Clock_::time_point since) const {
  return std::chrono::duration<double>(Clock_::now() - since).count();
}

void Progress::SetTotal(int runs) {
  std::lock_guard<std::mutex> lock(mutex_);
  total_ = std::max(0, runs);
}

void Progress::EndStage() {
  if (stage_.empty()) return;
  if (!options_.live) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), " done in %.1f s", Seconds(stage_start_));
    out_ << stage_ << (stage_detail_.empty() ? "" : " (" + stage_detail_ + ")") << buf << "\n";
    out_.flush();
  }
  stage_.clear();
  stage_detail_.clear();
}

void Progress::Stage(const std::string& name, const std::string& detail) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (closed_) return;
  EndStage();
  stage_ = name;
  stage_detail_ = detail;
  stage_start_ = Clock_::now();
}

int Progress::Begin(const std::string& label) {
  std::lock_guard<std::mutex> lock(mutex_);
  const int id = next_id_++;
  active_[id] = {label, 0.0, Clock_::now()};
  if (!work_started_) work_started_ = true, work_start_ = Clock_::now();
  return id;
}

void Progress::Advance(int id, double share) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = active_.find(id);
  if (it == active_.end()) return;
  it->second.share = std::clamp(share, 0.0, 1.0);
}

void Progress::End(int id, const std::string& line) {
  std::lock_guard<std::mutex> lock(mutex_);
  active_.erase(id);
  ++done_;
  char count[32];
  const int digits = static_cast<int>(std::to_string(total_).size());
  std::snprintf(count, sizeof(count), "[%*d/%d] ", digits, done_, total_);
  Erase();
  out_ << count << line << "\n";
  if (options_.live && !closed_) Draw();
  out_.flush();
}

void Progress::Print(const std::string& line) {
  std::lock_guard<std::mutex> lock(mutex_);
  Erase();
  out_ << line << (line.empty() || line.back() != '\n' ? "\n" : "");
  if (options_.live && !closed_) Draw();
  out_.flush();
}

void Progress::Close() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (closed_) return;
    EndStage();
    Erase();
    closed_ = true;
    out_.flush();
  }
  wake_.notify_all();
  if (redraw_.joinable()) redraw_.join();
}

std::string Progress::Block() const {
  // The share of the whole job: finished runs plus the parts of the running ones.
  double done = done_;
  for (const auto& [id, a] : active_) done += a.share;
  std::ostringstream s;
  s << options_.title << ": " << (stage_.empty() ? "starting" : stage_);
  if (!stage_detail_.empty()) s << " (" << stage_detail_ << ")";
  if (total_ > 0) s << " | " << options_.unit << " " << done_ << "/" << total_;
  s << " | elapsed " << Clock(Seconds(start_));
  if (work_started_ && total_ > 0) {
    const double f = done / total_;
    const double worked = Seconds(work_start_);
    // Too early to tell before 2 % of the work or 5 s.
    if (f >= 0.02 && worked >= 5)
      s << " | left ~" << Clock(worked * (1 - f) / f);
    else
      s << " | left ?";
  }
  s << "\n";
  for (const auto& [id, a] : active_) {
    char pct[16];
    std::snprintf(pct, sizeof(pct), " %3.0f %%", 100 * a.share);
    s << "  " << Bar(a.share, 24) << pct << "  " << a.label << " (" << Clock(Seconds(a.started)) << ")\n";
  }
  return s.str();
}

void Progress::Erase() {
  if (!options_.live || drawn_lines_ == 0) return;
  out_ << CursorUp(drawn_lines_) << kClearToEnd;
  drawn_lines_ = 0;
}

void Progress::Draw() {
  Erase();
  std::istringstream lines(Block());
  std::string line;
  while (std::getline(lines, line)) {
    out_ << Cut(line, options_.width) << "\n";
    ++drawn_lines_;
  }
  out_.flush();
}

void Progress::RedrawLoop() {
  const auto period = std::chrono::duration<double>(options_.redraw_s);
  std::unique_lock<std::mutex> lock(mutex_);
  while (!closed_) {
    // The elapsed time changes every second even when nothing else does.
    Draw();
    wake_.wait_for(lock, period, [this] { return closed_; });
  }
}

}  // namespace mozard::cli
