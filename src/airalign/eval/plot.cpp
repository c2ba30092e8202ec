#include "airalign/eval/plot.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <iterator>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"

namespace airalign::eval {

namespace {

// Matplotlib's tab10: distinct, colour-blind-friendlier than pure hues.
const char* const kPalette[] = {"#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
                                "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"};

// Text content and attribute values: XML-escaped, control bytes turned into spaces, invalid UTF-8 into '?', so
// that any label still gives a well-formed document.
std::string xml_text(std::string_view s) {
  std::string out;
  for (size_t i = 0; i < s.size();) {
    auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x80) {
      switch (c) {
        case '&':
          out += "&amp;";
          break;
        case '<':
          out += "&lt;";
          break;
        case '>':
          out += "&gt;";
          break;
        case '"':
          out += "&quot;";
          break;
        case '\'':
          out += "&apos;";
          break;
        default:
          out += c < 0x20 || c == 0x7f ? ' ' : static_cast<char>(c);
      }
      ++i;
      continue;
    }
    size_t len = c >= 0xF0 && c <= 0xF4 ? 4 : c >= 0xE0 ? 3 : c >= 0xC2 && c <= 0xDF ? 2 : 0;
    bool ok = len > 0 && i + len <= s.size();
    for (size_t k = 1; ok && k < len; ++k) ok = (static_cast<unsigned char>(s[i + k]) & 0xC0) == 0x80;
    if (ok && len == 3) {  // no overlong forms, no surrogates
      auto c1 = static_cast<unsigned char>(s[i + 1]);
      ok = !(c == 0xE0 && c1 < 0xA0) && !(c == 0xED && c1 >= 0xA0);
    }
    if (ok && len == 4) {
      auto c1 = static_cast<unsigned char>(s[i + 1]);
      ok = !(c == 0xF0 && c1 < 0x90) && !(c == 0xF4 && c1 >= 0x90);
    }
    if (ok) {
      out.append(s.substr(i, len));
      i += len;
    } else {
      out += '?';
      ++i;
    }
  }
  return out;
}

double nice_step(double raw) {
  double e = std::floor(std::log10(raw));
  double f = raw / std::pow(10.0, e);
  double nice = f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10;
  return nice * std::pow(10.0, e);
}

struct Axis {
  double lo = 0, hi = 1;  // in data units (log: the values, not their logs)
  bool log = false;
  double step = 1;  // linear tick step
  std::vector<double> ticks;

  // Fraction of the axis length, 0 at lo and 1 at hi.
  double frac(double v) const {
    if (log) return (std::log10(v) - std::log10(lo)) / (std::log10(hi) - std::log10(lo));
    return (v - lo) / (hi - lo);
  }
  std::string label(double v) const {
    if (log) return fmt::format("{:g}", v);
    double mag = std::max(std::abs(lo), std::abs(hi));
    if (mag >= 1e6 || step < 1e-5) return fmt::format("{:.3g}", v);
    int decimals = step >= 1 ? 0 : static_cast<int>(std::ceil(-std::log10(step) - 1e-9));
    return fmt::format("{:.{}f}", v, decimals);
  }
};

Axis linear_axis(double mn, double mx) {
  if (!(mx > mn)) {
    double pad = mn == 0 ? 1 : std::abs(mn) * 0.05;
    mn -= pad;
    mx += pad;
  }
  Axis a;
  a.step = nice_step((mx - mn) / 5);
  a.lo = std::floor(mn / a.step) * a.step;
  a.hi = std::ceil(mx / a.step) * a.step;
  for (int i = 0;; ++i) {
    double v = a.lo + i * a.step;
    if (v > a.hi + a.step * 1e-9) break;
    a.ticks.push_back(std::abs(v) < a.step * 1e-9 ? 0.0 : v);
  }
  return a;
}

Axis log_axis(double mn, double mx) {  // mn, mx > 0
  Axis a;
  a.log = true;
  int lo = static_cast<int>(std::floor(std::log10(mn))), hi = static_cast<int>(std::ceil(std::log10(mx)));
  if (hi == lo) ++hi;
  a.lo = std::pow(10.0, lo);
  a.hi = std::pow(10.0, hi);
  int every = std::max(1, (hi - lo + 7) / 8);
  for (int k = lo; k <= hi; k += every) {
    a.ticks.push_back(std::pow(10.0, k));
    if (hi - lo <= 2 && k < hi)
      for (double m : {2.0, 5.0}) a.ticks.push_back(m * std::pow(10.0, k));
  }
  std::sort(a.ticks.begin(), a.ticks.end());
  return a;
}

// The drawing area and the frame around it: title, subtitle, axes, ticks, grid, labels.
class Canvas {
 public:
  Canvas(PlotSize size, const std::string& title, const std::string& subtitle) : size_(size) {
    if (size.width < 200 || size.height < 150 || size.width > 20000 || size.height > 20000)
      fail("plot \"{}\": size {}x{} out of range (200x150 to 20000x20000)", title, size.width, size.height);
    x0_ = 75;
    x1_ = size.width - 20;
    y0_ = 52;
    y1_ = size.height - 55;
    fmt::format_to(out(),
                   "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                   "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" viewBox=\"0 0 {0} {1}\" "
                   "font-family=\"DejaVu Sans, Arial, sans-serif\">\n"
                   "<rect width=\"{0}\" height=\"{1}\" fill=\"white\"/>\n",
                   size.width, size.height);
    fmt::format_to(out(), "<text x=\"{:.1f}\" y=\"22\" font-size=\"16\" text-anchor=\"middle\">{}</text>\n",
                   size.width / 2.0, xml_text(title));
    if (!subtitle.empty())
      fmt::format_to(out(),
                     "<text x=\"{:.1f}\" y=\"40\" font-size=\"11\" fill=\"#555\" text-anchor=\"middle\">{}</text>\n",
                     size.width / 2.0, xml_text(subtitle));
  }

  double px(double v) const { return x0_ + x_.frac(v) * (x1_ - x0_); }
  double py(double v) const { return y1_ - y_.frac(v) * (y1_ - y0_); }

  void axes(const Axis& x, const Axis& y, const std::string& x_label, const std::string& y_label) {
    x_ = x;
    y_ = y;
    body_ += "<g class=\"grid\" stroke=\"#e5e5e5\" stroke-width=\"1\">\n";
    for (double t : x.ticks)
      fmt::format_to(out(), "<line x1=\"{0:.2f}\" y1=\"{1:.2f}\" x2=\"{0:.2f}\" y2=\"{2:.2f}\"/>\n", px(t), y0_, y1_);
    for (double t : y.ticks)
      fmt::format_to(out(), "<line x1=\"{1:.2f}\" y1=\"{0:.2f}\" x2=\"{2:.2f}\" y2=\"{0:.2f}\"/>\n", py(t), x0_, x1_);
    body_ += "</g>\n<g class=\"ticks\" font-size=\"11\" fill=\"#333\">\n";
    for (double t : x.ticks)
      fmt::format_to(out(), "<text x=\"{:.2f}\" y=\"{:.2f}\" text-anchor=\"middle\">{}</text>\n", px(t), y1_ + 16,
                     xml_text(x.label(t)));
    for (double t : y.ticks)
      fmt::format_to(out(), "<text x=\"{:.2f}\" y=\"{:.2f}\" text-anchor=\"end\">{}</text>\n", x0_ - 6, py(t) + 4,
                     xml_text(y.label(t)));
    body_ += "</g>\n";
    frame(x_label, y_label);
  }

  void frame(const std::string& x_label, const std::string& y_label) {
    fmt::format_to(out(),
                   "<rect class=\"frame\" x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" height=\"{:.2f}\" fill=\"none\" "
                   "stroke=\"#333\"/>\n",
                   x0_, y0_, x1_ - x0_, y1_ - y0_);
    fmt::format_to(out(), "<text x=\"{:.2f}\" y=\"{:.2f}\" font-size=\"13\" text-anchor=\"middle\">{}</text>\n",
                   (x0_ + x1_) / 2, static_cast<double>(size_.height) - 14, xml_text(x_label));
    double cy = (y0_ + y1_) / 2;
    fmt::format_to(out(),
                   "<text x=\"16\" y=\"{:.2f}\" font-size=\"13\" text-anchor=\"middle\" "
                   "transform=\"rotate(-90 16 {:.2f})\">{}</text>\n",
                   cy, cy, xml_text(y_label));
  }

  void no_data(const std::string& x_label, const std::string& y_label) {
    frame(x_label, y_label);
    fmt::format_to(out(),
                   "<text class=\"no-data\" x=\"{:.2f}\" y=\"{:.2f}\" font-size=\"18\" fill=\"#888\" "
                   "text-anchor=\"middle\">no data</text>\n",
                   (x0_ + x1_) / 2, (y0_ + y1_) / 2);
  }

  void legend(const std::vector<std::pair<std::string, const char*>>& entries) {
    if (entries.empty()) return;
    size_t longest = 0;
    for (const auto& e : entries) longest = std::max(longest, e.first.size());
    double w = 34 + 6.6 * static_cast<double>(std::min<size_t>(longest, 60)), h = 8 + 16.0 * entries.size();
    double lx = x1_ - w - 8, ly = y0_ + 8;
    fmt::format_to(out(),
                   "<g class=\"legend\" font-size=\"11\">\n<rect x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" "
                   "height=\"{:.2f}\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n",
                   lx, ly, w, h);
    for (size_t i = 0; i < entries.size(); ++i) {
      double y = ly + 12 + 16.0 * i;
      fmt::format_to(
          out(),
          "<line x1=\"{:.2f}\" y1=\"{:.2f}\" x2=\"{:.2f}\" y2=\"{:.2f}\" stroke=\"{}\" stroke-width=\"2\"/>\n"
          "<text x=\"{:.2f}\" y=\"{:.2f}\">{}</text>\n",
          lx + 6, y, lx + 26, y, entries[i].second, lx + 30, y + 4, xml_text(entries[i].first));
    }
    body_ += "</g>\n";
  }

  std::back_insert_iterator<std::string> out() { return std::back_inserter(body_); }
  std::string finish() { return body_ + "</svg>\n"; }

 private:
  PlotSize size_;
  double x0_, x1_, y0_, y1_;
  Axis x_, y_;
  std::string body_;
};

std::string skipped_note(size_t skipped, const char* what) {
  if (skipped == 0) return {};
  return fmt::format("{} {} skipped", skipped, what);
}

std::string join_notes(std::initializer_list<std::string> notes) {
  std::string s;
  for (const auto& n : notes) {
    if (n.empty()) continue;
    if (!s.empty()) s += "; ";
    s += n;
  }
  return s;
}

}  // namespace

std::string line_plot_svg(const LinePlot& plot, PlotSize size) {
  for (const auto& s : plot.series)
    if (s.y.size() != plot.x.size())
      fail("line plot \"{}\": series \"{}\" has {} values for {} x values", plot.title, s.name, s.y.size(),
           plot.x.size());
  auto drawable = [&](size_t i, double y) {
    return std::isfinite(plot.x[i]) && std::isfinite(y) && (!plot.log_y || y > 0);
  };
  double xmn = INFINITY, xmx = -INFINITY, ymn = INFINITY, ymx = -INFINITY;
  size_t skipped = 0, drawn = 0;
  for (const auto& s : plot.series)
    for (size_t i = 0; i < s.y.size(); ++i) {
      if (!drawable(i, s.y[i])) {
        ++skipped;
        continue;
      }
      ++drawn;
      xmn = std::min(xmn, plot.x[i]), xmx = std::max(xmx, plot.x[i]);
      ymn = std::min(ymn, s.y[i]), ymx = std::max(ymx, s.y[i]);
    }
  Canvas c(size, plot.title,
           skipped_note(skipped, plot.log_y ? "non-finite or non-positive points" : "non-finite points"));
  if (drawn == 0) {
    c.no_data(plot.x_label, plot.y_label);
    return c.finish();
  }
  c.axes(linear_axis(xmn, xmx), plot.log_y ? log_axis(ymn, ymx) : linear_axis(ymn, ymx), plot.x_label, plot.y_label);
  std::vector<std::pair<std::string, const char*>> legend;
  for (size_t k = 0; k < plot.series.size(); ++k) {
    const auto& s = plot.series[k];
    const char* color = kPalette[k % std::size(kPalette)];
    std::string points;
    size_t n = 0;
    for (size_t i = 0; i < s.y.size(); ++i)
      if (drawable(i, s.y[i])) {
        fmt::format_to(std::back_inserter(points), "{}{:.2f},{:.2f}", n++ ? " " : "", c.px(plot.x[i]), c.py(s.y[i]));
      }
    fmt::format_to(c.out(),
                   "<polyline class=\"series\" data-name=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.8\" "
                   "stroke-linejoin=\"round\" points=\"{}\"/>\n",
                   xml_text(s.name), color, points);
    if (n <= 30)  // short curves (and single points, which a polyline cannot show) get markers
      for (size_t i = 0; i < s.y.size(); ++i)
        if (drawable(i, s.y[i]))
          fmt::format_to(c.out(), "<circle cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"2.8\" fill=\"{}\"/>\n", c.px(plot.x[i]),
                         c.py(s.y[i]), color);
    legend.emplace_back(s.name, color);
  }
  c.legend(legend);
  return c.finish();
}

std::string histogram_svg(const Histogram& plot, PlotSize size) {
  if (plot.bins < 1 || plot.bins > 100000)
    fail("histogram \"{}\": bins = {} (expected 1..100000)", plot.title, plot.bins);
  if (plot.range && !(std::isfinite(plot.range->first) && std::isfinite(plot.range->second) &&
                      plot.range->first < plot.range->second))
    fail("histogram \"{}\": range [{}, {}] is not a finite interval", plot.title, plot.range->first,
         plot.range->second);
  size_t non_finite = 0, outside = 0;
  double mn = INFINITY, mx = -INFINITY;
  for (double v : plot.values) {
    if (!std::isfinite(v)) {
      ++non_finite;
    } else if (plot.range && (v < plot.range->first || v > plot.range->second)) {
      ++outside;
    } else {
      mn = std::min(mn, v), mx = std::max(mx, v);
    }
  }
  size_t n = plot.values.size() - non_finite - outside;
  std::string note =
      join_notes({n ? fmt::format("n = {}", n) : std::string(), skipped_note(non_finite, "non-finite values"),
                  skipped_note(outside, "values outside the range")});
  Canvas c(size, plot.title, note);
  if (n == 0) {
    c.no_data(plot.x_label, plot.y_label);
    return c.finish();
  }
  double lo = plot.range ? plot.range->first : mn, hi = plot.range ? plot.range->second : mx;
  if (!(hi > lo)) lo -= 0.5, hi += 0.5;
  std::vector<size_t> counts(plot.bins, 0);
  for (double v : plot.values) {
    if (!std::isfinite(v) || v < lo || v > hi) continue;
    auto b = static_cast<size_t>((v - lo) / (hi - lo) * plot.bins);
    ++counts[std::min(b, counts.size() - 1)];
  }
  size_t top = *std::max_element(counts.begin(), counts.end());
  Axis x = linear_axis(lo, hi), y = linear_axis(0, static_cast<double>(top));
  c.axes(x, y, plot.x_label, plot.y_label);
  auto bars = c.out();
  for (int b = 0; b < plot.bins; ++b) {
    if (counts[b] == 0) continue;
    double l = c.px(lo + (hi - lo) * b / plot.bins), r = c.px(lo + (hi - lo) * (b + 1) / plot.bins);
    double t = c.py(static_cast<double>(counts[b])), base = c.py(0);
    fmt::format_to(bars,
                   "<rect class=\"bar\" x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" height=\"{:.2f}\" fill=\"{}\" "
                   "stroke=\"white\" stroke-width=\"0.5\"/>\n",
                   l, t, std::max(r - l, 0.5), base - t, kPalette[0]);
  }
  return c.finish();
}

std::string scatter_svg(const ScatterPlot& plot, PlotSize size) {
  if (plot.x.size() != plot.y.size())
    fail("scatter plot \"{}\": {} x values but {} y values", plot.title, plot.x.size(), plot.y.size());
  if (plot.max_points == 0) fail("scatter plot \"{}\": max_points must be at least 1", plot.title);
  std::vector<size_t> valid;
  for (size_t i = 0; i < plot.x.size(); ++i)
    if (std::isfinite(plot.x[i]) && std::isfinite(plot.y[i])) valid.push_back(i);
  size_t stride = (valid.size() + plot.max_points - 1) / std::max<size_t>(plot.max_points, 1);
  stride = std::max<size_t>(stride, 1);
  size_t shown = (valid.size() + stride - 1) / stride;
  std::string note = join_notes({valid.empty() ? std::string() : fmt::format("n = {}", valid.size()),
                                 stride > 1 ? fmt::format("{} shown (1 in {})", shown, stride) : std::string(),
                                 skipped_note(plot.x.size() - valid.size(), "non-finite points")});
  Canvas c(size, plot.title, note);
  if (valid.empty()) {
    c.no_data(plot.x_label, plot.y_label);
    return c.finish();
  }
  double xmn = INFINITY, xmx = -INFINITY, ymn = INFINITY, ymx = -INFINITY;
  for (size_t i : valid) {
    xmn = std::min(xmn, plot.x[i]), xmx = std::max(xmx, plot.x[i]);
    ymn = std::min(ymn, plot.y[i]), ymx = std::max(ymx, plot.y[i]);
  }
  if (plot.diagonal) {
    xmn = ymn = std::min(xmn, ymn);
    xmx = ymx = std::max(xmx, ymx);
  }
  Axis x = linear_axis(xmn, xmx), y = linear_axis(ymn, ymx);
  c.axes(x, y, plot.x_label, plot.y_label);
  if (plot.diagonal) {
    double lo = std::max(x.lo, y.lo), hi = std::min(x.hi, y.hi);
    fmt::format_to(
        c.out(),
        "<line class=\"diagonal\" x1=\"{:.2f}\" y1=\"{:.2f}\" x2=\"{:.2f}\" y2=\"{:.2f}\" stroke=\"#d62728\" "
        "stroke-width=\"1\" stroke-dasharray=\"5,4\"/>\n",
        c.px(lo), c.py(lo), c.px(hi), c.py(hi));
  }
  auto dots = c.out();
  fmt::format_to(dots, "<g class=\"points\" fill=\"#1f77b4\" fill-opacity=\"0.45\">\n");
  for (size_t k = 0; k < valid.size(); k += stride) {
    size_t i = valid[k];
    fmt::format_to(dots, "<circle cx=\"{:.2f}\" cy=\"{:.2f}\" r=\"1.8\"/>\n", c.px(plot.x[i]), c.py(plot.y[i]));
  }
  fmt::format_to(dots, "</g>\n");
  return c.finish();
}

std::string bar_chart_svg(const BarChart& plot, PlotSize size) {
  const size_t n = plot.categories.size();
  if (n == 0) fail("bar chart \"{}\": no categories", plot.title);
  if (plot.series.empty()) fail("bar chart \"{}\": no series", plot.title);
  size_t missing = 0;
  double top = 0;
  for (const auto& s : plot.series) {
    if (s.y.size() != n)
      fail("bar chart \"{}\": series \"{}\" has {} values for {} categories", plot.title, s.name, s.y.size(), n);
    if (!s.error.empty() && s.error.size() != n)
      fail("bar chart \"{}\": series \"{}\" has {} errors for {} categories", plot.title, s.name, s.error.size(), n);
    for (size_t i = 0; i < n; ++i) {
      const double v = s.y[i], e = s.error.empty() ? 0.0 : s.error[i];
      if (std::isnan(v)) {
        ++missing;
        continue;
      }
      if (!std::isfinite(v) || v < 0)
        fail("bar chart \"{}\": series \"{}\", {}: value {} (expected finite and >= 0)", plot.title, s.name,
             plot.categories[i], v);
      if (!std::isnan(e) && (!std::isfinite(e) || e < 0))
        fail("bar chart \"{}\": series \"{}\", {}: error {} (expected finite and >= 0)", plot.title, s.name,
             plot.categories[i], e);
      top = std::max(top, v + (std::isnan(e) ? 0.0 : e));
    }
  }
  Canvas c(size, plot.title,
           missing ? fmt::format("{} missing value{} (no bar)", missing, missing == 1 ? "" : "s") : "");
  if (missing == n * plot.series.size()) {
    c.no_data(plot.x_label, plot.y_label);
    return c.finish();
  }
  Axis x;
  x.lo = 0;
  x.hi = static_cast<double>(n);
  Axis y = linear_axis(0, top > 0 ? top : 1);
  c.axes(x, y, plot.x_label, plot.y_label);
  auto o = c.out();
  // Category labels under their group, staggered on two lines so that long names do not overlap.
  for (size_t i = 0; i < n; ++i)
    fmt::format_to(
        o, "<text class=\"category\" x=\"{:.2f}\" y=\"{:.2f}\" font-size=\"11\" text-anchor=\"middle\">{}</text>\n",
        c.px(static_cast<double>(i) + 0.5), c.py(y.lo) + (i % 2 ? 30 : 16), xml_text(plot.categories[i]));
  const double group = 0.8, bar = group / static_cast<double>(plot.series.size());
  std::vector<std::pair<std::string, const char*>> legend;
  for (size_t k = 0; k < plot.series.size(); ++k) {
    const auto& s = plot.series[k];
    const char* colour = kPalette[k % 10];
    legend.emplace_back(s.name, colour);
    for (size_t i = 0; i < n; ++i) {
      if (std::isnan(s.y[i])) continue;
      const double l = static_cast<double>(i) + 0.1 + bar * static_cast<double>(k);
      const double xl = c.px(l), xr = c.px(l + bar), yt = c.py(s.y[i]), yb = c.py(0);
      fmt::format_to(o,
                     "<rect class=\"bar\" x=\"{:.2f}\" y=\"{:.2f}\" width=\"{:.2f}\" height=\"{:.2f}\" fill=\"{}\">"
                     "<title>{}: {:.6g}</title></rect>\n",
                     xl, yt, std::max(xr - xl - 1, 0.5), yb - yt, colour, xml_text(plot.categories[i] + ", " + s.name),
                     s.y[i]);
      const double e = s.error.empty() ? NAN : s.error[i];
      if (std::isnan(e) || e == 0) continue;
      const double xm = (xl + xr) / 2, y_hi = c.py(s.y[i] + e), y_lo = c.py(std::max(s.y[i] - e, 0.0));
      fmt::format_to(
          o,
          "<path class=\"whisker\" d=\"M{0:.2f} {1:.2f}V{2:.2f}M{3:.2f} {1:.2f}H{4:.2f}M{3:.2f} {2:.2f}H{4:.2f}\" "
          "stroke=\"#222\" stroke-width=\"1.2\" fill=\"none\"/>\n",
          xm, y_hi, y_lo, xm - 4, xm + 4);
    }
  }
  c.legend(legend);
  return c.finish();
}

std::string xml_escape(std::string_view text) {
  // Line breaks kept (a <pre> block of a report): each line escaped on its own.
  std::string out;
  for (size_t start = 0;;) {
    const size_t nl = text.find('\n', start);
    out += xml_text(text.substr(start, nl == std::string_view::npos ? std::string_view::npos : nl - start));
    if (nl == std::string_view::npos) return out;
    out += '\n';
    start = nl + 1;
  }
}

void write_svg(const std::filesystem::path& path, const std::string& svg) {
  write_file_atomic(path, svg);
}

}  // namespace airalign::eval
