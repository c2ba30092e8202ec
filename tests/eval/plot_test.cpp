// SVG plots: well-formed XML, one polyline per series, NaN/inf skipped, degenerate inputs drawn sensibly.
#include "airalign/eval/plot.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <regex>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "test_util.h"

namespace airalign::eval {
namespace {

// A small XML well-formedness check (enough for the subset an SVG writer emits): balanced, properly nested
// elements, quoted attributes with escaped values, escaped text, one root element <svg>.
std::string xml_problem(const std::string& s) {
  std::vector<std::string> stack;
  size_t i = 0, roots = 0;
  auto check_text = [&](size_t a, size_t b) -> std::string {
    for (size_t k = a; k < b; ++k) {
      if (s[k] == '<') return "raw '<' in text";
      if (s[k] == '&') {
        size_t semi = s.find(';', k);
        if (semi == std::string::npos || semi > b) return "unterminated entity";
        std::string ent = s.substr(k, semi - k + 1);
        if (ent != "&amp;" && ent != "&lt;" && ent != "&gt;" && ent != "&quot;" && ent != "&apos;")
          return "unknown entity " + ent;
      }
    }
    return {};
  };
  if (s.rfind("<?xml", 0) == 0) i = s.find("?>") + 2;
  while (i < s.size()) {
    size_t lt = s.find('<', i);
    if (lt == std::string::npos) lt = s.size();
    std::string p = check_text(i, lt);
    if (!p.empty()) return p;
    if (lt != s.size() && stack.empty()) {
      for (size_t k = i; k < lt; ++k)
        if (!std::isspace(static_cast<unsigned char>(s[k]))) return "text outside the root";
    }
    if (lt == s.size()) break;
    size_t gt = lt;
    char quote = 0;
    for (++gt; gt < s.size(); ++gt) {
      if (quote) {
        if (s[gt] == quote)
          quote = 0;
        else if (s[gt] == '<')
          return "raw '<' in an attribute";
      } else if (s[gt] == '"' || s[gt] == '\'') {
        quote = s[gt];
      } else if (s[gt] == '>') {
        break;
      }
    }
    if (gt >= s.size()) return "unterminated tag";
    std::string tag = s.substr(lt + 1, gt - lt - 1);
    if (!tag.empty() && tag[0] == '/') {
      if (stack.empty() || stack.back() != tag.substr(1)) return "mismatched </" + tag.substr(1) + ">";
      stack.pop_back();
    } else {
      bool self = !tag.empty() && tag.back() == '/';
      static const std::regex elem(R"(^([A-Za-z][\w.-]*)((\s+[A-Za-z][\w:.-]*="[^"<]*")*)\s*/?$)");
      std::smatch mt;
      if (!std::regex_match(tag, mt, elem)) return "malformed tag <" + tag.substr(0, 60) + ">";
      std::string p2 = check_text(lt + 1, gt);  // entities inside attribute values
      if (!p2.empty()) return p2 + " in <" + mt[1].str() + ">";
      if (stack.empty()) ++roots;
      if (stack.empty() && mt[1] != "svg") return "root is not <svg>";
      if (!self) stack.push_back(mt[1]);
    }
    i = gt + 1;
  }
  if (!stack.empty()) return "unclosed <" + stack.back() + ">";
  if (roots != 1) return "expected one root element, found " + std::to_string(roots);
  return {};
}

size_t count(const std::string& s, const std::string& what) {
  size_t n = 0;
  for (size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
  return n;
}

// All numbers in `points="..."` attributes and cx/cy/x/y attributes, which must lie on the canvas.
void expect_on_canvas(const std::string& svg, PlotSize size) {
  static const std::regex num_attr(R"re(\s(cx|cy|x|y|x1|x2|y1|y2)="(-?[0-9.]+)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), num_attr); it != std::sregex_iterator(); ++it) {
    double v = std::stod((*it)[2]);
    bool is_x = (*it)[1].str()[0] == 'x' || (*it)[1].str() == "cx";
    EXPECT_GE(v, 0) << (*it)[0];
    EXPECT_LE(v, is_x ? size.width : size.height) << (*it)[0];
  }
  static const std::regex pts(R"re(points="([^"]*)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), pts); it != std::sregex_iterator(); ++it) {
    std::string p = (*it)[1];
    static const std::regex pair(R"((-?[0-9.]+),(-?[0-9.]+))");
    for (auto jt = std::sregex_iterator(p.begin(), p.end(), pair); jt != std::sregex_iterator(); ++jt) {
      EXPECT_GE(std::stod((*jt)[1]), 0);
      EXPECT_LE(std::stod((*jt)[1]), size.width);
      EXPECT_GE(std::stod((*jt)[2]), 0);
      EXPECT_LE(std::stod((*jt)[2]), size.height);
    }
  }
  EXPECT_EQ(svg.find("nan"), std::string::npos);
  EXPECT_EQ(svg.find("inf"), std::string::npos);
}

std::vector<std::string> polyline_points(const std::string& svg) {
  std::vector<std::string> out;
  static const std::regex re(R"re(<polyline[^>]*points="([^"]*)")re");
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), re); it != std::sregex_iterator(); ++it)
    out.push_back((*it)[1]);
  return out;
}

size_t point_count(const std::string& points) {
  return points.empty() ? 0 : count(points, " ") + 1;
}

TEST(PlotXmlCheck, CatchesBrokenDocuments) {
  // The checker itself must be able to fail.
  EXPECT_EQ(xml_problem("<svg><g></g></svg>"), "");
  EXPECT_NE(xml_problem("<svg><g></svg>"), "");
  EXPECT_NE(xml_problem("<svg><text>a < b</text></svg>"), "");
  EXPECT_NE(xml_problem("<svg><text>a & b</text></svg>"), "");
  EXPECT_NE(xml_problem("<svg x=1/>"), "");
  EXPECT_NE(xml_problem("<svg/><svg/>"), "");
}

TEST(Plot, LinePlotOnePolylinePerSeries) {
  LinePlot p;
  p.title = "training";
  p.x_label = "epoch";
  p.y_label = "loss";
  for (int e = 0; e < 100; ++e) p.x.push_back(e);
  Series a{"train", {}}, b{"held-out", {}}, c{"score", {}};
  for (int e = 0; e < 100; ++e) {
    a.y.push_back(1.0 / (e + 1));
    b.y.push_back(1.2 / (e + 1) + 0.01);
    c.y.push_back(0.5 - 0.001 * e);
  }
  p.series = {a, b, c};
  std::string svg = line_plot_svg(p);
  EXPECT_EQ(xml_problem(svg), "");
  auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 3u);
  for (const auto& l : lines) EXPECT_EQ(point_count(l), 100u);
  EXPECT_NE(svg.find(">held-out</text>"), std::string::npos);  // legend
  EXPECT_NE(svg.find(">epoch</text>"), std::string::npos);
  EXPECT_NE(svg.find(">training</text>"), std::string::npos);
  EXPECT_GE(count(svg, "<g class=\"ticks\""), 1u);
  expect_on_canvas(svg, {});
  // Larger y is higher on the page: the first point of "train" (1.0) lies above its last (0.01).
  auto first_y = std::stod(lines[0].substr(lines[0].find(',') + 1));
  auto last_y = std::stod(lines[0].substr(lines[0].rfind(',') + 1));
  EXPECT_LT(first_y, last_y);
}

TEST(Plot, NonFinitePointsAreSkipped) {
  LinePlot p{"t", "x", "y", {0, 1, 2, 3, 4}, {{"s", {1, NAN, 3, INFINITY, 5}}, {"u", {1, 2, 3, 4, 5}}}};
  p.x[4] = 4;
  std::string svg = line_plot_svg(p);
  EXPECT_EQ(xml_problem(svg), "");
  auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(point_count(lines[0]), 3u);
  EXPECT_EQ(point_count(lines[1]), 5u);
  EXPECT_NE(svg.find("2 non-finite points skipped"), std::string::npos);
  expect_on_canvas(svg, {});
  // A non-finite x drops that point from every series.
  p.x[0] = NAN;
  auto lines2 = polyline_points(line_plot_svg(p));
  EXPECT_EQ(point_count(lines2[0]), 2u);
  EXPECT_EQ(point_count(lines2[1]), 4u);
}

TEST(Plot, LogScaleSkipsNonPositive) {
  LinePlot p{"loss", "epoch", "loss", {1, 2, 3, 4}, {{"train", {1e-1, 0, 1e-3, -1}}}, true};
  std::string svg = line_plot_svg(p);
  EXPECT_EQ(xml_problem(svg), "");
  auto lines = polyline_points(svg);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(point_count(lines[0]), 2u);
  EXPECT_NE(svg.find("2 non-finite or non-positive points skipped"), std::string::npos);
  // Decade ticks 0.001, 0.01, 0.1 appear as labels.
  EXPECT_NE(svg.find(">0.001</text>"), std::string::npos);
  EXPECT_NE(svg.find(">0.01</text>"), std::string::npos);
  EXPECT_NE(svg.find(">0.1</text>"), std::string::npos);
  // 0.01 (a decade between) sits halfway between 0.1 and 0.001 in y.
  auto ys = [&](const std::string& label) {
    std::smatch m;
    std::regex re("y=\"([0-9.]+)\" text-anchor=\"end\">" + label + "</text>");
    EXPECT_TRUE(std::regex_search(svg, m, re)) << label;
    return std::stod(m[1]);
  };
  EXPECT_NEAR(ys("0.01"), (ys("0.1") + ys("0.001")) / 2, 0.02);
  expect_on_canvas(svg, {});
}

TEST(Plot, ConstantSeriesAndSinglePoint) {
  LinePlot flat{"flat", "x", "y", {0, 1, 2}, {{"c", {5, 5, 5}}}};
  std::string svg = line_plot_svg(flat);
  EXPECT_EQ(xml_problem(svg), "");
  expect_on_canvas(svg, {});
  EXPECT_GE(count(svg, "text-anchor=\"end\">"), 2u);  // y ticks around 5
  LinePlot zero{"zero", "x", "y", {0, 1}, {{"c", {0, 0}}}};
  expect_on_canvas(line_plot_svg(zero), {});
  LinePlot one{"one", "x", "y", {3}, {{"only", {0.25}}}};
  std::string s1 = line_plot_svg(one);
  EXPECT_EQ(xml_problem(s1), "");
  auto lines = polyline_points(s1);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(point_count(lines[0]), 1u);
  EXPECT_EQ(count(s1, "<circle"), 1u);  // a polyline of one point is invisible: it gets a marker
  expect_on_canvas(s1, {});
}

TEST(Plot, EmptyInputGivesAnEmptyStatePlot) {
  LinePlot none{"nothing yet", "epoch", "loss", {}, {}};
  std::string svg = line_plot_svg(none);
  EXPECT_EQ(xml_problem(svg), "");
  EXPECT_NE(svg.find(">no data</text>"), std::string::npos);
  LinePlot all_nan{"nan", "epoch", "loss", {0, 1}, {{"a", {NAN, NAN}}}};
  std::string s2 = line_plot_svg(all_nan);
  EXPECT_EQ(xml_problem(s2), "");
  EXPECT_NE(s2.find(">no data</text>"), std::string::npos);
  EXPECT_EQ(xml_problem(histogram_svg({"h", "x", "count", {}, 10, {}})), "");
  EXPECT_NE(histogram_svg({"h", "x", "count", {NAN}, 10, {}}).find(">no data<"), std::string::npos);
  EXPECT_NE(scatter_svg({"s", "x", "y", {}, {}}).find(">no data<"), std::string::npos);
}

TEST(Plot, InconsistentInputFails) {
  EXPECT_THROW(line_plot_svg({"t", "x", "y", {0, 1, 2}, {{"short", {1, 2}}}}), Error);
  EXPECT_THROW(histogram_svg({"h", "x", "count", {1, 2}, 0, {}}), Error);
  EXPECT_THROW(histogram_svg({"h", "x", "count", {1, 2}, 10, std::make_pair(2.0, 1.0)}), Error);
  EXPECT_THROW(histogram_svg({"h", "x", "count", {1, 2}, 10, std::make_pair(0.0, NAN)}), Error);
  EXPECT_THROW(scatter_svg({"s", "x", "y", {1, 2}, {1}}), Error);
  EXPECT_THROW(line_plot_svg({"t", "x", "y", {0}, {{"a", {1}}}}, {10, 10}), Error);
}

TEST(Plot, HistogramCounts) {
  // Values into 3 bins over [0, 3]: bin 0 gets {0, 0.5}, bin 1 {1, 1.5, 1.9}, bin 2 {2.5, 3} (3 = the top edge).
  Histogram h{"errors", "deg", "count", {0, 0.5, 1, 1.5, 1.9, 2.5, 3, NAN, 7}, 3, std::make_pair(0.0, 3.0)};
  std::string svg = histogram_svg(h);
  EXPECT_EQ(xml_problem(svg), "");
  std::regex re(R"re(<rect class="bar" x="([0-9.]+)" y="([0-9.]+)" width="([0-9.]+)" height="([0-9.]+)")re");
  std::vector<double> heights, widths;
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), re); it != std::sregex_iterator(); ++it) {
    widths.push_back(std::stod((*it)[3]));
    heights.push_back(std::stod((*it)[4]));
  }
  ASSERT_EQ(heights.size(), 3u);
  EXPECT_NEAR(heights[0] / heights[1], 2.0 / 3, 1e-3);
  EXPECT_NEAR(heights[2] / heights[1], 2.0 / 3, 1e-3);
  EXPECT_NEAR(widths[0], widths[2], 0.02);
  EXPECT_NE(svg.find("n = 7"), std::string::npos);
  EXPECT_NE(svg.find("1 non-finite values skipped"), std::string::npos);
  EXPECT_NE(svg.find("1 values outside the range skipped"), std::string::npos);
  expect_on_canvas(svg, {});
  // All values equal: one bar, still drawn.
  std::string same = histogram_svg({"same", "x", "count", {2, 2, 2}, 5, {}});
  EXPECT_EQ(count(same, "class=\"bar\""), 1u);
  expect_on_canvas(same, {});
}

TEST(Plot, ScatterThinsAndDrawsTheDiagonal) {
  ScatterPlot s{"pred vs true", "true heading", "predicted heading", {}, {}, true, 10};
  for (int i = 0; i < 100; ++i) {
    s.x.push_back(i);
    s.y.push_back(i + (i % 7) - 3);
  }
  s.x[5] = INFINITY;
  std::string svg = scatter_svg(s);
  EXPECT_EQ(xml_problem(svg), "");
  EXPECT_EQ(count(svg, "<circle"), 10u);  // 99 finite points, every 10th
  EXPECT_EQ(count(svg, "class=\"diagonal\""), 1u);
  EXPECT_NE(svg.find("n = 99"), std::string::npos);
  EXPECT_NE(svg.find("1 non-finite points skipped"), std::string::npos);
  expect_on_canvas(svg, {});
  s.max_points = 1000;
  s.diagonal = false;
  std::string all = scatter_svg(s);
  EXPECT_EQ(count(all, "<circle"), 99u);
  EXPECT_EQ(count(all, "class=\"diagonal\""), 0u);
}

TEST(Plot, BarChartGroupsSeriesAndDrawsWhiskers) {
  // Two series over three categories; "paper" has no value for the last one.
  BarChart b{"score per row", "row", "score", {"main", "folds3", "no_rel_ang"},
             {{"ours", {0.002, 0.004, 0.003}, {0.0005, 0.0, NAN}}, {"paper", {0.001, 0.002, NAN}, {}}}};
  std::string svg = bar_chart_svg(b);
  EXPECT_EQ(xml_problem(svg), "");
  std::regex re(R"re(<rect class="bar" x="([0-9.]+)" y="([0-9.]+)" width="([0-9.]+)" height="([0-9.]+)")re");
  std::vector<double> x, h;
  for (auto it = std::sregex_iterator(svg.begin(), svg.end(), re); it != std::sregex_iterator(); ++it) {
    x.push_back(std::stod((*it)[1]));
    h.push_back(std::stod((*it)[4]));
  }
  ASSERT_EQ(h.size(), 5u);  // 3 + 2 (the missing paper value draws none)
  // Heights are proportional to the values (the y axis starts at 0): ours 2 : 4 : 3, paper 1 : 2.
  EXPECT_NEAR(h[1] / h[0], 2.0, 0.01);
  EXPECT_NEAR(h[2] / h[0], 1.5, 0.01);
  EXPECT_NEAR(h[3] / h[0], 0.5, 0.01);
  EXPECT_NEAR(h[4] / h[0], 1.0, 0.01);
  // Each paper bar sits right of the matching ours bar, in the same group.
  EXPECT_GT(x[3], x[0]);
  EXPECT_LT(x[3], x[1]);
  EXPECT_EQ(count(svg, "class=\"whisker\""), 1u);  // a zero or NaN error draws none
  EXPECT_EQ(count(svg, "class=\"category\""), 3u);
  EXPECT_NE(svg.find("1 missing value (no bar)"), std::string::npos);
  EXPECT_NE(svg.find("no_rel_ang"), std::string::npos);
  expect_on_canvas(svg, {});
  // Every value missing: the empty-state plot.
  EXPECT_NE(bar_chart_svg({"none", "row", "score", {"a"}, {{"s", {NAN}, {}}}}).find("no data"), std::string::npos);
  // Inconsistent or impossible input is an error naming the plot.
  test::expect_error([] { bar_chart_svg({"t", "x", "y", {"a", "b"}, {{"s", {1}, {}}}}); }, "bar chart \"t\"");
  test::expect_error([] { bar_chart_svg({"t", "x", "y", {"a"}, {{"s", {1}, {1, 2}}}}); }, "bar chart \"t\"");
  test::expect_error([] { bar_chart_svg({"t", "x", "y", {"a"}, {{"s", {-1}, {}}}}); }, "bar chart \"t\"");
  test::expect_error([] { bar_chart_svg({"t", "x", "y", {"a"}, {{"s", {1}, {INFINITY}}}}); }, "bar chart \"t\"");
  test::expect_error([] { bar_chart_svg({"t", "x", "y", {}, {}}); }, "bar chart \"t\"");
}

TEST(Plot, LabelsAreEscaped) {
  LinePlot p{"a<b & \"c\" 'd' \x01 \xFF end °", "x > 0", "y", {0, 1}, {{"</polyline>", {1, 2}}}};
  std::string svg = line_plot_svg(p);
  EXPECT_EQ(xml_problem(svg), "");
  EXPECT_NE(svg.find("a&lt;b &amp; &quot;c&quot; &apos;d&apos;   ? end °"), std::string::npos) << svg;
  EXPECT_EQ(polyline_points(svg).size(), 1u);
}

TEST(Plot, XmlEscapeKeepsLineBreaks) {
  EXPECT_EQ(xml_escape("a<b\n & \"c\"\t\n\xFF"), "a&lt;b\n &amp; &quot;c&quot; \n?");
}

TEST(Plot, WritesAtomicallyAndXmllintAgrees) {
  test::TempDir dir;
  std::string path = dir.str("curves.svg");
  LinePlot p{
      "curves", "epoch", "score", {0, 1, 2, 3}, {{"fold 0", {0.5, 0.2, 0.1, 0.05}}, {"fold 1", {0.6, 0.3, NAN, 0.04}}}};
  write_svg(path, line_plot_svg(p));
  EXPECT_EQ(read_file(path), line_plot_svg(p));
  // An independent XML parser, where one is installed (Debian's libxml2-utils).
  if (std::system("command -v xmllint >/dev/null 2>&1") == 0) {
    EXPECT_EQ(std::system(("xmllint --noout " + test::shell_quote(path)).c_str()), 0);
  }
}

}  // namespace
}  // namespace airalign::eval
