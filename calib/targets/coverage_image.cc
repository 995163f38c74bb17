#include "calib/targets/coverage_image.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace eurocalib::targets {
namespace {

// Python's round() of a / b: to the nearest integer, halves to even (nearbyint in the default
// rounding mode).
int RoundDiv(int a, int b) { return static_cast<int>(std::nearbyint(static_cast<double>(a) / b)); }

// The image area: the counts in colour where there are corners, the empty cells hatched, the grid.
cv::Mat CoverageArea(const Eigen::MatrixXd& counts, const Eigen::MatrixXi& cells, int w, int h, double top) {
  cv::Mat img(h, w, CV_8UC3, cv::Scalar::all(255));
  if (counts.size() > 0) {
    // level = round(log1p(count) / log1p(top) * 255): a log scale keeps the sparse borders visible.
    cv::Mat level(static_cast<int>(counts.rows()), static_cast<int>(counts.cols()), CV_8UC1);
    cv::Mat seen_bins(level.size(), CV_8UC1);
    for (int r = 0; r < level.rows; ++r)
      for (int c = 0; c < level.cols; ++c) {
        level.at<uint8_t>(r, c) =
            static_cast<uint8_t>(std::nearbyint(std::log1p(counts(r, c)) / std::log1p(top) * 255.0));
        seen_bins.at<uint8_t>(r, c) = counts(r, c) > 0;
      }
    cv::Mat colour, colour_big, seen;
    cv::applyColorMap(level, colour, cv::COLORMAP_VIRIDIS);
    cv::resize(seen_bins, seen, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    cv::resize(colour, colour_big, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    colour_big.copyTo(img, seen);
  }
  const cv::Scalar grey(190, 190, 190), light(215, 215, 215);
  const int g = static_cast<int>(cells.rows());
  for (int i = 0; i < g; ++i)
    for (int j = 0; j < g; ++j) {
      if (cells(i, j)) continue;
      const int x0 = RoundDiv(j * w, g), x1 = RoundDiv((j + 1) * w, g);
      const int y0 = RoundDiv(i * h, g), y1 = RoundDiv((i + 1) * h, g);
      if (x1 <= x0 || y1 <= y0) continue;
      cv::Mat cell = img(cv::Rect(x0, y0, x1 - x0, y1 - y0));
      for (int d = -(y1 - y0); d < x1 - x0; d += 12)  // "//" hatching, clipped to the cell
        cv::line(cell, {d, y1 - y0}, {d + (y1 - y0), 0}, grey, 1, cv::LINE_AA);
    }
  for (int k = 1; k < g; ++k) {
    cv::line(img, {RoundDiv(k * w, g), 0}, {RoundDiv(k * w, g), h - 1}, light, 1);
    cv::line(img, {0, RoundDiv(k * h, g)}, {w - 1, RoundDiv(k * h, g)}, light, 1);
  }
  return img;
}

}  // namespace

std::vector<std::uint8_t> DrawCoveragePng(const Eigen::MatrixXd& counts, const Eigen::MatrixXi& cells,
                                          int width, int height, const std::string& title,
                                          const std::string& subtitle) {
  if (cells.rows() != cells.cols() || cells.rows() < 1)
    throw std::invalid_argument("DrawCoveragePng: cells must be a square grid");
  const int w = std::max(1, width), h = std::max(1, height);
  const double top = counts.size() > 0 ? std::max(counts.maxCoeff(), 1.0) : 1.0;
  // Margins: title above, pixel ticks left and below, the colour bar right.
  const int left = 48, right = 150, above = 46, below = 40;
  cv::Mat canvas(h + above + below, w + left + right, CV_8UC3, cv::Scalar::all(255));
  CoverageArea(counts, cells, w, h, top).copyTo(canvas(cv::Rect(left, above, w, h)));
  const cv::Scalar black(0, 0, 0);
  cv::rectangle(canvas, {left - 1, above - 1}, {left + w, above + h}, black, 1);
  auto text = [&](const std::string& s, int x, int y, double scale = 0.42) {
    cv::putText(canvas, s, {x, y}, cv::FONT_HERSHEY_SIMPLEX, scale, black, 1, cv::LINE_AA);
  };
  for (int u = 0; u < w; u += 100) {
    const std::string s = std::to_string(u);
    cv::line(canvas, {left + u, above + h}, {left + u, above + h + 4}, black, 1);
    text(s, left + u - 4 * static_cast<int>(s.size()), above + h + 18);
  }
  for (int v = 0; v < h; v += 100) {
    const std::string s = std::to_string(v);
    cv::line(canvas, {left - 4, above + v}, {left - 1, above + v}, black, 1);
    text(s, left - 8 - 8 * static_cast<int>(s.size()), above + v + 5);
  }
  text("u [px]", left + w / 2 - 20, above + h + 34);
  text("v", 6, above + h / 2);
  text(title, left, 17, 0.5);
  text(subtitle, left, 37);
  // The colour bar: linspace(255, 0, h) truncated to uint8, as numpy computes it.
  const int bar_x = left + w + 16;
  cv::Mat ramp_level(h, 1, CV_8UC1), ramp;
  const double step = h > 1 ? -255.0 / (h - 1) : 0.0;
  for (int i = 0; i < h; ++i)
    ramp_level.at<uint8_t>(i, 0) = static_cast<uint8_t>(h > 1 && i == h - 1 ? 0.0 : i * step + 255.0);
  cv::applyColorMap(ramp_level, ramp, cv::COLORMAP_VIRIDIS);
  cv::repeat(ramp, 1, 14, canvas(cv::Rect(bar_x, above, 14, h)));
  char top_text[32];
  std::snprintf(top_text, sizeof(top_text), "%.0f", top);
  text(top_text, bar_x + 18, above + 10);
  text("1", bar_x + 18, above + h);
  text("corners per", bar_x + 18, above + h / 2 - 8, 0.36);
  text("16x16 px (log)", bar_x + 18, above + h / 2 + 8, 0.36);
  std::vector<std::uint8_t> png;
  if (!cv::imencode(".png", canvas, png)) throw std::runtime_error("DrawCoveragePng: PNG encoding failed");
  return png;
}

}  // namespace eurocalib::targets
