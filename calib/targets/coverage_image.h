// The picture of where in the image corners were seen (`eurocalib detect`'s coverage.png).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace eurocalib::targets {

// PNG bytes of a width x height picture: `counts` (corners per bin, rows top to bottom, empty
// when there are none) in viridis on a log scale, bins without a corner white; the cells.rows()
// x cells.cols() grid outlined, cells with no corner hatched; the title and subtitle above,
// pixel ticks left and below, a colour bar to the right. Drawn here rather than in Python so
// that `detect` need not load the cv2 module for one figure (its import alone took longer than
// detecting a hundred frames); the drawing is eurocalib.detection.write_coverage_png's.
std::vector<std::uint8_t> DrawCoveragePng(const Eigen::MatrixXd& counts, const Eigen::MatrixXi& cells,
                                          int width, int height, const std::string& title,
                                          const std::string& subtitle);

}  // namespace eurocalib::targets
