// Small hand-written SVG plots for what users would rather see than read (training curves, error histograms,
// predicted vs true): axes with "nice" ticks, labels, title, legend. No dependency; an SVG opens in any browser.
// Non-finite points (and points <= 0 on a log axis) are skipped and counted in the subtitle; a plot without any
// drawable point is an empty-state plot that says "no data" (so a trainer can write its curves from epoch 0).
// Inconsistent input (series lengths that differ from x, zero bins, a bad range) is an error.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace airalign::eval {

struct PlotSize {
  int width = 800, height = 500;  // pixels
};

struct Series {
  std::string name;
  std::vector<double> y;  // one per LinePlot::x
};

// Several named series over one shared x axis (e.g. epochs), one polyline each.
struct LinePlot {
  std::string title, x_label, y_label;
  std::vector<double> x;
  std::vector<Series> series;
  bool log_y = false;
};

struct Histogram {
  std::string title, x_label, y_label = "count";
  std::vector<double> values;
  int bins = 50;
  std::optional<std::pair<double, double>> range;  // [lo, hi]; values outside it are counted in the subtitle
};

// Points (x_i, y_i), e.g. true vs predicted. With `diagonal`, both axes share one range and the line y = x is
// drawn. More than `max_points` points are thinned by a fixed stride (deterministic), said in the subtitle.
struct ScatterPlot {
  std::string title, x_label, y_label;
  std::vector<double> x, y;
  bool diagonal = true;
  size_t max_points = 20000;
};

// Grouped bars: one group per category, one bar per series, with an optional ± whisker per bar (e.g. mean ± sd
// over seeds). A NaN value draws no bar (a series without a value for that category, counted in the subtitle); a
// negative value or error is an error. The y axis starts at 0.
struct BarSeries {
  std::string name;
  std::vector<double> y;      // one per category
  std::vector<double> error;  // empty, or one per category (NaN: no whisker)
};

struct BarChart {
  std::string title, x_label, y_label;
  std::vector<std::string> categories;
  std::vector<BarSeries> series;
};

std::string line_plot_svg(const LinePlot& plot, PlotSize size = {});
std::string histogram_svg(const Histogram& plot, PlotSize size = {});
std::string scatter_svg(const ScatterPlot& plot, PlotSize size = {});
std::string bar_chart_svg(const BarChart& plot, PlotSize size = {});

// Text for XML and HTML content or attribute values: escaped, control bytes but line breaks turned into spaces,
// invalid UTF-8 into '?' (what every label of these plots goes through).
std::string xml_escape(std::string_view text);

// Writes an SVG document atomically.
void write_svg(const std::filesystem::path& path, const std::string& svg);

}  // namespace airalign::eval
