#pragma once
/// \file A minimal SVG canvas for the demo's and the sweep's plots (self-contained files that a
/// browser or the report opens), printf-style formatting of one or two numbers, and the escaping
/// of text for XML and HTML.

#include <algorithm>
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

// A minimal SVG canvas with a data-to-pixel transform.
class Svg {
 public:
  Svg(int width, int height, double x0, double x1, double y0, double y1, bool equal_axes, int margin = 50)
      : w_(width), h_(height), m_(margin) {
    if (x1 <= x0) x1 = x0 + 1;
    if (y1 <= y0) y1 = y0 + 1;
    sx_ = (w_ - 2 * m_) / (x1 - x0);
    sy_ = (h_ - 2 * m_) / (y1 - y0);
    if (equal_axes) sx_ = sy_ = std::min(sx_, sy_);
    x0_ = x0, y0_ = y0;
    out_ << "<svg xmlns='http://www.w3.org/2000/svg' width='" << w_ << "' height='" << h_
         << "' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n";
  }
  double X(double x) const { return m_ + (x - x0_) * sx_; }
  double Y(double y) const { return h_ - m_ - (y - y0_) * sy_; }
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
  void Text(double px, double py, const std::string& text, const std::string& anchor = "start",
            const std::string& color = "black") {
    out_ << Fmt2("<text x='%.1f' y='%.1f' ", px, py) << "text-anchor='" << anchor << "' fill='" << color << "'>"
         << EscapeXml(text) << "</text>\n";
  }
  void Axes(const std::string& xlabel, const std::string& ylabel, double x0, double x1, double y0, double y1) {
    out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(x0), Y(y0)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(x1), Y(y0));
    out_ << Fmt2("<line x1='%.1f' y1='%.1f' ", X(x0), Y(y0)) << Fmt2("x2='%.1f' y2='%.1f' stroke='black'/>\n", X(x0), Y(y1));
    for (int i = 0; i <= 4; ++i) {
      const double xv = x0 + (x1 - x0) * i / 4, yv = y0 + (y1 - y0) * i / 4;
      Text(X(xv), Y(y0) + 15, Fmt("%.4g", xv), "middle");
      Text(X(x0) - 5, Y(yv) + 4, Fmt("%.3g", yv), "end");
    }
    Text((X(x0) + X(x1)) / 2, h_ - 10, xlabel, "middle");
    out_ << "<text x='14' y='" << h_ / 2 << "' transform='rotate(-90 14 " << h_ / 2 << ")' text-anchor='middle'>"
         << EscapeXml(ylabel) << "</text>\n";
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
  int w_, h_, m_;
  double sx_ = 1, sy_ = 1, x0_ = 0, y0_ = 0;
  std::ostringstream out_;
};

}  // namespace mozard::demo
