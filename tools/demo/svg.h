#pragma once
/// \file A minimal SVG canvas for the demo's and the sweep's plots (self-contained files that a
/// browser or the report opens), printf-style formatting of one or two numbers, and the escaping
/// of text for XML and HTML.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace mozard::demo {

inline std::string Fmt(const char* format, double a) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), format, a);
  return buf;
}
inline std::string Fmt2(const char* format, double a, double b) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), format, a, b);
  return buf;
}

/// `text` with & < > " ' replaced by entities: safe in XML/HTML text and quoted attributes.
inline std::string EscapeXml(const std::string& text) {
  std::string out;
  out.reserve(text.size());
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      case '\'': out += "&#39;"; break;
      default: out += c;
    }
  }
  return out;
}

/// A round tick step for `range` split in about `ticks` parts: 1, 2 or 5 times a power of ten.
inline double NiceStep(double range, int ticks) {
  if (!(range > 0) || ticks < 1) return 1.0;
  const double raw = range / ticks;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  const double n = raw / magnitude;
  return (n < 1.5 ? 1.0 : n < 3.0 ? 2.0 : n < 7.0 ? 5.0 : 10.0) * magnitude;
}

/// The multiples of `step` in [lo, hi].
inline std::vector<double> TickValues(double lo, double hi, double step) {
  std::vector<double> out;
  for (double k = std::ceil(lo / step - 1e-9); k * step <= hi + 1e-9 * step; ++k) out.push_back(k * step + 0.0);
  return out;
}

/// A minimal SVG canvas with a data-to-pixel transform. The plot area is the canvas without
/// `margin` on the left, right and bottom and `top` at the top (a band for a legend); with
/// `equal_axes` one metre is as long in x as in y and the data are centred in the plot area.
class Svg {
 public:
  Svg(int width, int height, double x0, double x1, double y0, double y1, bool equal_axes, int margin = 50,
      int top = -1)
      : w_(width), h_(height), m_(margin), top_(top < 0 ? margin : top) {
    if (x1 <= x0) x1 = x0 + 1;
    if (y1 <= y0) y1 = y0 + 1;
    const double pw = w_ - 2 * m_, ph = h_ - m_ - top_;
    sx_ = pw / (x1 - x0);
    sy_ = ph / (y1 - y0);
    if (equal_axes) {
      sx_ = sy_ = std::min(sx_, sy_);
      ox_ = (pw - (x1 - x0) * sx_) / 2;
      oy_ = (ph - (y1 - y0) * sy_) / 2;
    }
    x0_ = x0, y0_ = y0;
    out_ << "<svg xmlns='http://www.w3.org/2000/svg' width='" << w_ << "' height='" << h_ << "' viewBox='0 0 "
         << w_ << " " << h_
         << "' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n";
  }
  int width() const { return w_; }
  int height() const { return h_; }
  double X(double x) const { return m_ + ox_ + (x - x0_) * sx_; }
  double Y(double y) const { return h_ - m_ - oy_ - (y - y0_) * sy_; }
  void Polyline(const std::vector<std::pair<double, double>>& pts, const std::string& color, double width,
                double opacity = 1.0) {
    if (pts.size() < 2) return;
    out_ << "<polyline fill='none' stroke='" << color << "' stroke-width='" << width << "' stroke-opacity='"
         << opacity << "' points='";
    for (const auto& [x, y] : pts) out_ << Fmt2("%.1f,%.1f ", X(x), Y(y));
    out_ << "'/>\n";
  }
  void Dot(double x, double y, double r, const std::string& color) {
    out_ << Fmt2("<circle cx='%.1f' cy='%.1f' ", X(x), Y(y)) << "r='" << r << "' fill='" << color << "'/>\n";
  }
  void Rect(double x, double y, double w, double h, const std::string& color) {  // data units, y up
    out_ << Fmt2("<rect x='%.1f' y='%.1f' ", X(x), Y(y + h)) << Fmt2("width='%.1f' height='%.1f' ", w * sx_, h * sy_)
         << "fill='" << color << "'/>\n";
  }
  void PixelRect(double px, double py, double w, double h, const std::string& color) {  // pixels
    out_ << Fmt2("<rect x='%.1f' y='%.1f' ", px, py) << Fmt2("width='%.1f' height='%.1f' ", w, h) << "fill='"
         << color << "'/>\n";
  }
  void Text(double px, double py, const std::string& text, const std::string& anchor = "start",
            const std::string& color = "black") {
    out_ << Fmt2("<text x='%.1f' y='%.1f' ", px, py) << "text-anchor='" << anchor << "' fill='" << color << "'>"
         << EscapeXml(text) << "</text>\n";
  }
  /// Paints the margins white: what was drawn beyond the plot area (map elements outside the
  /// drive's extent) does not reach the legend band or the axes' labels.
  void Mask() {
    const double pw = w_ - 2 * m_, ph = h_ - m_ - top_;
    out_ << "<g fill='white'><rect x='0' y='0' width='" << w_ << "' height='" << top_ << "'/>"
         << "<rect x='0' y='" << h_ - m_ << "' width='" << w_ << "' height='" << m_ << "'/>"
         << "<rect x='0' y='" << top_ << "' width='" << m_ << "' height='" << ph << "'/>"
         << "<rect x='" << m_ + pw << "' y='" << top_ << "' width='" << m_ << "' height='" << ph << "'/></g>\n";
  }
  /// Axis lines along x0 and y0 with ticks at round values (NiceStep); `x_ticks` false for an
  /// axis of categories that the caller labels itself.
  void Axes(const std::string& xlabel, const std::string& ylabel, double x0, double x1, double y0, double y1,
            bool x_ticks = true) {
    out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(x0), Y(y0)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(x1), Y(y0));
    out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(x0), Y(y0)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(x0), Y(y1));
    if (x_ticks) {
      for (double v : TickValues(x0, x1, NiceStep(x1 - x0, 5))) {
        out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(v), Y(y0)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(v), Y(y0) + 4);
        Text(X(v), Y(y0) + 16, Fmt("%g", v), "middle");
      }
    }
    for (double v : TickValues(y0, y1, NiceStep(y1 - y0, 5))) {
      out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(x0) - 4, Y(v)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(x0), Y(v));
      Text(X(x0) - 6, Y(v) + 4, Fmt("%g", v), "end");
    }
    // Under the tick labels, not at the canvas' bottom (equal axes may centre the data higher).
    if (!xlabel.empty()) Text((X(x0) + X(x1)) / 2, std::min(h_ - 6.0, Y(y0) + 34), xlabel, "middle");
    out_ << "<text x='14' y='" << h_ / 2 << "' transform='rotate(-90 14 " << h_ / 2 << ")' text-anchor='middle'>"
         << EscapeXml(ylabel) << "</text>\n";
  }
  /// A scale bar of `length` data units with its label, its right end at pixel (px, py).
  void ScaleBar(double length, double px, double py, const std::string& label) {
    const double x0 = px - length * sx_;
    out_ << Fmt2("<path d='M%.1f %.1f ", x0, py - 5) << Fmt("v5 H%.1f v-5' fill='none' stroke='black' ", px)
         << "stroke-width='1.5'/>\n";
    Text((x0 + px) / 2, py - 8, label, "middle");
  }
  /// The document as it is so far, closed.
  std::string Document() const { return out_.str() + "</svg>\n"; }
  bool Save(const std::string& path, std::string* error) {
    std::ofstream f(path);
    f << out_.str() << "</svg>\n";
    if (!f) {
      if (error) *error = path + ": cannot write";
      return false;
    }
    return true;
  }

 private:
  int w_, h_, m_, top_;
  double sx_ = 1, sy_ = 1, x0_ = 0, y0_ = 0, ox_ = 0, oy_ = 0;
  std::ostringstream out_;
};

}  // namespace mozard::demo
