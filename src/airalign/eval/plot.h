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

std::string line_plot_svg(const LinePlot& plot, PlotSize size = {});
std::string histogram_svg(const Histogram& plot, PlotSize size = {});
std::string scatter_svg(const ScatterPlot& plot, PlotSize size = {});

// Writes an SVG document atomically.
void write_svg(const std::filesystem::path& path, const std::string& svg);

}  // namespace airalign::eval
