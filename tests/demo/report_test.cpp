// The demo's report: report.html is well formed (every tag closed, every table row with as many
// cells as its header, text escaped), Table I holds the JSON report's recall figures, and the
// stretches without localization are found with their length and most frequent cause.
#include <gtest/gtest.h>

#include <map>
#include <regex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "report.h"
#include "svg.h"

namespace mozard::demo {
namespace {

// ---- a small HTML checker: tags balanced, text and attributes without raw < > or stray & ----

struct Element {
  std::string name;
  std::map<std::string, std::string> attributes;
  std::string text;  // the text inside, tags removed
  std::vector<Element> children;
};

bool IsVoid(const std::string& name) {
  return name == "meta" || name == "br" || name == "img" || name == "hr" || name == "link" || name == "input";
}

// Entities as the report writes them.
bool EntityAt(const std::string& s, std::size_t i) {
  static const std::regex entity(R"(^&(amp|lt|gt|quot|#[0-9]+);)");
  return std::regex_search(s.substr(i, 8), entity);
}

// Parses `html` into a tree; false with a message at the first error.
bool Parse(const std::string& html, Element* root, std::string* error) {
  std::vector<Element*> stack = {root};
  std::size_t i = 0;
  while (i < html.size()) {
    const char c = html[i];
    if (c == '&') {
      if (!EntityAt(html, i)) return *error = "stray & at " + std::to_string(i), false;
      stack.back()->text += c;
      ++i;
      continue;
    }
    if (c == '>') return *error = "raw > in text at " + std::to_string(i), false;
    if (c != '<') {
      stack.back()->text += c;
      ++i;
      continue;
    }
    if (html.compare(i, 2, "<!") == 0) {  // <!DOCTYPE html>
      i = html.find('>', i) + 1;
      continue;
    }
    const std::size_t end = html.find('>', i);
    if (end == std::string::npos) return *error = "unclosed tag at " + std::to_string(i), false;
    std::string tag = html.substr(i + 1, end - i - 1);
    i = end + 1;
    if (tag.empty()) return *error = "empty tag", false;
    if (tag[0] == '/') {
      const std::string name = tag.substr(1);
      if (stack.size() < 2 || stack.back()->name != name)
        return *error = "</" + name + "> closes <" + stack.back()->name + ">", false;
      stack.pop_back();
      continue;
    }
    const bool self_closing = tag.back() == '/';
    if (self_closing) tag.pop_back();
    Element e;
    std::size_t p = tag.find_first_of(" \n");
    e.name = tag.substr(0, p);
    static const std::regex attribute(R"re(([A-Za-z_:][-A-Za-z0-9_:.]*)=("([^"]*)"|'([^']*)'))re");
    const std::string rest = p == std::string::npos ? "" : tag.substr(p);
    for (std::sregex_iterator it(rest.begin(), rest.end(), attribute), last; it != last; ++it) {
      const std::string value = (*it)[3].matched ? (*it)[3].str() : (*it)[4].str();
      if (value.find('<') != std::string::npos) return *error = "raw < in an attribute of <" + e.name + ">", false;
      for (std::size_t k = value.find('&'); k != std::string::npos; k = value.find('&', k + 1))
        if (!EntityAt(value, k)) return *error = "stray & in an attribute of <" + e.name + ">", false;
      e.attributes[(*it)[1].str()] = value;
    }
    stack.back()->children.push_back(e);
    Element* added = &stack.back()->children.back();
    if (e.name == "style") {  // raw text up to </style>
      const std::size_t close = html.find("</style>", i);
      if (close == std::string::npos) return *error = "unclosed <style>", false;
      i = close + 8;
      continue;
    }
    if (!self_closing && !IsVoid(e.name)) stack.push_back(added);
  }
  if (stack.size() != 1) return *error = "<" + stack.back()->name + "> never closed", false;
  return true;
}

void Collect(const Element& e, const std::string& name, std::vector<const Element*>* out) {
  for (const auto& c : e.children) {
    if (c.name == name) out->push_back(&c);
    Collect(c, name, out);
  }
}

std::string AllText(const Element& e) {
  std::string s = e.text;
  for (const auto& c : e.children) s += AllText(c);
  return s;
}

int Cells(const Element& row) {
  int n = 0;
  for (const auto& c : row.children) {
    if (c.name != "td" && c.name != "th") continue;
    const auto span = c.attributes.find("colspan");
    n += span == c.attributes.end() ? 1 : std::stoi(span->second);
  }
  return n;
}

// ---- a DemoResult like the quick demo's, with text that needs escaping ----

RunResult Run(const std::string& system, int map, int session, double recall) {
  RunResult r;
  r.system = system;
  r.map_sessions = map;
  r.map_label = MapLabel(map);
  r.session = session;
  r.session_name = "s" + std::to_string(session);
  r.eval.recall = recall;
  r.eval.planar_m.median = 0.07;
  r.curb_recall = recall * 0.9;
  r.visual_recall = recall * 0.8;
  r.timings = {{"curbstones", 100, 1.5, 1.2, 3.0}, {"frame_total", 200, 2.0, 1.8, 5.0}};
  return r;
}

DemoResult Result() {
  DemoResult d;
  // Maps (s1) and (s1;s2) against the sessions after them; s5 is the reversed one (base map only).
  double recall = 0.9512;
  for (const char* system : {"MOZARD", "VIZARD"}) {
    for (int k = 2; k <= 5; ++k) d.runs.push_back(Run(system, 1, k, recall += 0.0071));
    for (int k = 3; k <= 4; ++k) d.runs.push_back(Run(system, 2, k, recall += 0.0013));
  }
  for (auto& r : d.runs)
    if (r.session == 5) r.route = "reversed";
  LostStretch l;
  l.start_m = 120;
  l.length_m = 14.5;
  l.frames = 40;
  l.state = "dead_reckoning";
  l.cause = "visual_keypoints: a <b> & \"c\"";
  l.cause_example = "visual_keypoints: a <b> & \"c\" 'd'";
  l.cause_frames = 31;
  d.runs[0].lost = {l};
  for (auto& r : d.runs)
    if (r.session == 2) r.session_name = "s2<&>";  // must come out escaped
  return d;
}

TEST(HtmlReport, IsWellFormedAndEscapesText) {
  const DemoResult d = Result();
  const std::string html = HtmlReport(d, {{"a plot <with> & title", "<svg xmlns='http://www.w3.org/2000/svg'><text>x</text></svg>"}});
  Element root;
  std::string error;
  ASSERT_TRUE(Parse(html, &root, &error)) << error;
  EXPECT_NE(html.find("s2&lt;&amp;&gt;"), std::string::npos);
  EXPECT_EQ(html.find("s2<&>"), std::string::npos);
  EXPECT_NE(html.find("visual_keypoints: a &lt;b&gt; &amp; &quot;c&quot;"), std::string::npos);
  EXPECT_NE(html.find("a plot &lt;with&gt; &amp; title"), std::string::npos);
  std::vector<const Element*> svgs;
  Collect(root, "svg", &svgs);
  EXPECT_EQ(svgs.size(), 1u);
  // Self-contained: no external style sheet, script or image.
  EXPECT_EQ(html.find("<link"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("src="), std::string::npos);
}

TEST(HtmlReport, EveryTableRowHasTheHeadersCells) {
  Element root;
  std::string error;
  ASSERT_TRUE(Parse(HtmlReport(Result(), {}), &root, &error)) << error;
  std::vector<const Element*> tables;
  Collect(root, "table", &tables);
  EXPECT_EQ(tables.size(), 9u);  // four of Table I, modality, along-track, runtime, lost summary, lost
  for (const Element* table : tables) {
    std::vector<const Element*> rows;
    Collect(*table, "tr", &rows);
    ASSERT_GE(rows.size(), 2u) << table->attributes.at("id");
    for (const Element* row : rows) EXPECT_EQ(Cells(*row), Cells(*rows[0])) << table->attributes.at("id");
  }
}

TEST(HtmlReport, TableOneHoldsTheRecallOfTheJsonReport) {
  const DemoResult d = Result();
  Element root;
  std::string error;
  ASSERT_TRUE(Parse(HtmlReport(d, {}), &root, &error)) << error;
  std::vector<const Element*> tables;
  Collect(root, "table", &tables);
  const Element* table1 = nullptr;
  for (const Element* t : tables)
    if (t->attributes.at("id") == "table1-recall") table1 = t;
  ASSERT_NE(table1, nullptr);
  std::vector<const Element*> rows;
  Collect(*table1, "tr", &rows);
  ASSERT_EQ(rows.size(), 3u);       // header + maps (s1), (s1;s2)
  EXPECT_EQ(Cells(*rows[0]), 5);    // corner + s2..s5
  EXPECT_NE(AllText(*rows[0]).find("s5 (reversed)"), std::string::npos);

  // The JSON report's recall of each run, by system, map and session.
  const auto json = nlohmann::json::parse(d.ToJson());
  std::map<std::tuple<std::string, std::string, std::string>, double> recall;
  for (const auto& r : json["runs"]) recall[{r["system"], r["map"], r["session"]}] = r["eval"]["recall"];
  ASSERT_EQ(recall.size(), d.runs.size());

  std::vector<const Element*> cells;
  Collect(*table1, "td", &cells);
  int filled = 0, empty = 0;
  for (const Element* cell : cells) {
    if (!cell->attributes.count("data-map")) {
      EXPECT_EQ(AllText(*cell), "-");
      ++empty;
      continue;
    }
    ++filled;
    // The attribute holds the escaped session name; the JSON the raw one.
    std::string session = cell->attributes.at("data-session");
    session = std::regex_replace(session, std::regex("&lt;"), "<");
    session = std::regex_replace(session, std::regex("&gt;"), ">");
    session = std::regex_replace(session, std::regex("&amp;"), "&");
    const std::string map = cell->attributes.at("data-map");
    ASSERT_EQ(cell->children.size(), 2u);
    for (const Element& span : cell->children) {
      const std::string system = span.attributes.at("class") == "mozard" ? "MOZARD" : "VIZARD";
      const auto it = recall.find({system, map, session});
      ASSERT_NE(it, recall.end()) << system << " " << map << " " << session;
      EXPECT_EQ(span.text, system + " " + Fmt("%.2f", 100 * it->second));
      recall.erase(it);
    }
  }
  EXPECT_EQ(filled, 6);  // (s1): s2..s5, (s1;s2): s3, s4
  EXPECT_EQ(empty, 2);   // (s1;s2) meets neither s2 nor s5
  EXPECT_TRUE(recall.empty()) << recall.size() << " runs missing from Table I";
}

TEST(HtmlReport, AlongTrackTableHasARowPerRunOfEverySystemWithItsFigures) {
  DemoResult d = Result();
  const std::size_t before = d.runs.size();
  for (std::size_t i = 0; i < before; ++i) {
    if (d.runs[i].system != "MOZARD") continue;
    RunResult r = d.runs[i];
    r.system = "MOZARD+poles+road_markings";
    r.eval.along_m.median = 0.018;
    r.eval.along_m.p90 = 0.046 + 0.001 * r.session;
    if (r.session == 3) {  // a run with stretches without facades
      r.open_eval.reference_poses = 100;
      r.open_eval.recall = 0.995;
      r.open_eval.along_m.median = 0.021;
      r.open_eval.along_m.p90 = 0.051;
    }
    d.runs.push_back(r);
  }
  Element root;
  std::string error;
  ASSERT_TRUE(Parse(HtmlReport(d, {}), &root, &error)) << error;
  std::vector<const Element*> tables;
  Collect(root, "table", &tables);
  const Element* along = nullptr;
  for (const Element* t : tables)
    if (t->attributes.at("id") == "along") along = t;
  ASSERT_NE(along, nullptr);
  std::vector<const Element*> rows;
  Collect(*along, "tr", &rows);
  ASSERT_EQ(rows.size(), 1 + d.runs.size());  // the header and every run
  int mixes = 0, open = 0;
  for (std::size_t i = 1; i < rows.size(); ++i) {
    std::vector<const Element*> cells;
    Collect(*rows[i], "td", &cells);
    ASSERT_EQ(cells.size(), 7u);
    if (AllText(*cells[2]) != "MOZARD+poles+road_markings") continue;
    ++mixes;
    const std::string session = AllText(*cells[1]);
    const int k = session[1] - '0';
    EXPECT_EQ(AllText(*cells[4]), Fmt2("%.3f [%.3f]", 0.018, 0.046 + 0.001 * k)) << session;
    if (k == 3) {
      ++open;
      EXPECT_EQ(AllText(*cells[5]), "99.50 %");
      EXPECT_EQ(AllText(*cells[6]), "0.021 [0.051]");
    } else {
      EXPECT_EQ(AllText(*cells[6]), "-") << session;
    }
  }
  EXPECT_EQ(mixes, 6);  // (s1): s2..s5, (s1;s2): s3, s4
  EXPECT_EQ(open, 2);   // s3 on both maps
}

// ---- the stretches without localization ----

// 1 m/s along x for 100 s, a pose every 0.1 s.
std::vector<session::StampedPose> Straight() {
  std::vector<session::StampedPose> ref;
  for (int i = 0; i <= 1000; ++i) {
    session::StampedPose p;
    p.stamp = Stamp::FromSeconds(0.1 * i);
    p.pose = Pose::FromXYZYaw(0.1 * i, 0, 0, 0);
    ref.push_back(p);
  }
  return ref;
}

TEST(FindLostStretches, LengthFramesAndMostFrequentCause) {
  std::vector<FrameOutcome> frames;
  for (int i = 0; i < 1000; ++i) {
    FrameOutcome f;
    f.stamp = Stamp::FromSeconds(0.1 * i);
    const double t = 0.1 * i;
    f.localized = !(i >= 200 && i < 300) && !(i == 500) && !(i >= 950);
    f.state = "tracking";
    if (!f.localized) {
      f.state = "dead_reckoning";
      // The curb reason's numbers change from frame to frame: one kind all the same.
      if (i % 3 != 0) f.reasons.push_back("curbstones: NDT score " + Fmt("%.3f", 0.01 * (i % 7)) +
                                          " below P_min 1.200 (" + std::to_string(i % 40) + " % of the points)");
      if (i % 2 == 0) f.reasons.push_back("visual_keypoints: too few descriptor matches");
    }
    (void)t;
    frames.push_back(f);
  }
  const auto lost = FindLostStretches(frames, Straight(), 0.15, 1.0);
  // 20.0-30.0 s: the hold of the frame at 19.9 s ends at 20.05; frame 500 alone is covered by
  // the hold of 499 up to 50.05 and then 50.1 is localized: 0.05 m, below 1 m; the end from
  // 94.9 + 0.15 to 100.
  ASSERT_EQ(lost.size(), 2u);
  EXPECT_NEAR(lost[0].start_m, 20.05, 1e-6);
  EXPECT_NEAR(lost[0].length_m, 9.95, 1e-6);
  EXPECT_NEAR(lost[0].start_s, 20.05, 1e-6);
  EXPECT_NEAR(lost[0].duration_s, 9.95, 1e-6);
  EXPECT_EQ(lost[0].frames, 100);
  EXPECT_EQ(lost[0].state, "dead_reckoning");
  EXPECT_EQ(lost[0].cause, "curbstones: NDT score # below P_min #");
  EXPECT_EQ(lost[0].cause_frames, 67);  // i % 3 != 0 for i in 200..299: 100 - 33
  EXPECT_NE(lost[0].cause_example.find("NDT score 0.0"), std::string::npos);
  EXPECT_NEAR(lost[1].start_m, 95.05, 1e-6);
  EXPECT_NEAR(lost[1].length_m, 4.95, 1e-6);
  EXPECT_EQ(lost[1].frames, 50);
}

TEST(FindLostStretches, NeverLocalizedIsOneStretchOverTheDrive) {
  std::vector<FrameOutcome> frames;
  for (int i = 0; i < 1000; ++i) frames.push_back({Stamp::FromSeconds(0.1 * i), false, "initializing", {}});
  const auto lost = FindLostStretches(frames, Straight(), 0.15, 1.0);
  ASSERT_EQ(lost.size(), 1u);
  EXPECT_NEAR(lost[0].start_m, 0.0, 1e-9);
  EXPECT_NEAR(lost[0].length_m, 100.0, 1e-6);
  EXPECT_EQ(lost[0].cause, "");
  EXPECT_EQ(lost[0].state, "initializing");
}

TEST(Svg, RoundTicks) {
  EXPECT_DOUBLE_EQ(NiceStep(1164.8, 5), 200.0);
  EXPECT_DOUBLE_EQ(NiceStep(1.0, 5), 0.2);
  EXPECT_DOUBLE_EQ(NiceStep(30.0, 5), 5.0);
  EXPECT_DOUBLE_EQ(NiceStep(35.0, 5), 10.0);
  EXPECT_DOUBLE_EQ(NiceStep(3000.0, 5), 500.0);
  const auto ticks = TickValues(-31.4, 1133.4, NiceStep(1164.8, 5));
  EXPECT_EQ(ticks, (std::vector<double>{0, 200, 400, 600, 800, 1000}));
  // Each label is a round number, never 291.2 / 582.3.
  for (double t : TickValues(0, 1, 0.2)) EXPECT_EQ(Fmt("%g", t).size() <= 3, true) << t;
}

TEST(Svg, EqualAxesCentreTheDataInThePlotArea) {
  // A drive 1000 m wide and 200 m high on a 1100 x 600 canvas (margin 60, band 64 at the top):
  // the width decides the scale, the data sit in the middle of the plot area's height.
  Svg svg(1100, 600, 0, 1000, 0, 200, true, 60, 64);
  EXPECT_NEAR(svg.X(0), 60, 1e-9);
  EXPECT_NEAR(svg.X(1000), 1040, 1e-9);
  const double top = svg.Y(200), bottom = svg.Y(0);
  EXPECT_NEAR(bottom - top, 200 * 0.98, 1e-9);  // 980 px for 1000 m
  EXPECT_NEAR((top - 64) - (600 - 60 - bottom), 0, 1e-9);  // as much room above as below
  // Text is escaped in the SVG too.
  svg.Text(1, 1, "a<b&c");
  EXPECT_NE(svg.Document().find("a&lt;b&amp;c"), std::string::npos);
}

TEST(EscapeXml, ReplacesTheFiveCharacters) {
  EXPECT_EQ(EscapeXml("a<b>&\"c\"'d'"), "a&lt;b&gt;&amp;&quot;c&quot;&#39;d&#39;");
  EXPECT_EQ(EscapeXml("plain"), "plain");
}

}  // namespace
}  // namespace mozard::demo
