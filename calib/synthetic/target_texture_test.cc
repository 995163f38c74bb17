#include "calib/synthetic/target_texture.h"

#include <gtest/gtest.h>

extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/tag36h11.h>
}

namespace eurocalib::synthetic {
namespace {

io::TargetConfig EurocGrid() { return io::TargetConfig::AprilGrid(6, 6, 0.088, 0.3); }

// Reading the cells back in libapriltag's bit order gives the family's code: the texture
// prints the codes, with the 2-cell border all black.
TEST(TargetTexture, TagCellsEncodeTheTag36h11Codes) {
  apriltag_family_t* family = tag36h11_create();
  for (int id : {0, 1, 7, 35, 586}) {
    const auto cells = Tag36h11Cells(id);
    uint64_t code = 0;
    for (uint32_t i = 0; i < family->nbits; ++i) {
      code = (code << 1) | (cells[(family->bit_y[i] + 1) * 10 + family->bit_x[i] + 1] ? 1 : 0);
    }
    EXPECT_EQ(code, family->codes[id]) << "tag " << id;
    for (int r = 0; r < 10; ++r)
      for (int c = 0; c < 10; ++c)
        if (r < 2 || r > 7 || c < 2 || c > 7) EXPECT_FALSE(cells[r * 10 + c]) << r << "," << c;
  }
  EXPECT_THROW(Tag36h11Cells(587), std::invalid_argument);
  tag36h11_destroy(family);
}

// Kalibr geometry: every grid point is an X-junction between a tag's border and a gap square.
TEST(TargetTexture, AprilGridCornersAreXJunctions) {
  const io::TargetConfig target = EurocGrid();
  const TargetTexture tex(target);
  const float black = tex.appearance().black, white = tex.appearance().white;
  const double e = 1e-4;
  for (int k = 0; k < target.NumTags(); ++k) {
    const auto ids = target.TagCornerIds(k);
    const Eigen::Vector3d bl = target.Point(ids[0]), tr = target.Point(ids[2]);
    // Inside the tag next to each corner: black border. Diagonally outside: black gap square.
    // Beside the corner outside the tag: white.
    EXPECT_EQ(tex.Reflectance(bl.x() + e, bl.y() + e), black);
    EXPECT_EQ(tex.Reflectance(bl.x() - e, bl.y() - e), black);
    EXPECT_EQ(tex.Reflectance(bl.x() - e, bl.y() + e), white);
    EXPECT_EQ(tex.Reflectance(bl.x() + e, bl.y() - e), white);
    EXPECT_EQ(tex.Reflectance(tr.x() - e, tr.y() - e), black);
    EXPECT_EQ(tex.Reflectance(tr.x() + e, tr.y() + e), black);
    EXPECT_EQ(tex.Reflectance(tr.x() + e, tr.y() - e), white);
  }
  // Outside the sheet: background.
  EXPECT_EQ(tex.Reflectance(-1.0, 0.3), tex.appearance().background);
}

TEST(TargetTexture, CheckerboardCornersAlternate) {
  const io::TargetConfig t = io::TargetConfig::Checkerboard(7, 6, 0.06, 0.06);
  const TargetTexture tex(t);
  const double e = 1e-4;
  for (int id = 0; id < t.NumPoints(); ++id) {
    const Eigen::Vector3d p = t.Point(id);
    const float a = tex.Reflectance(p.x() + e, p.y() + e), b = tex.Reflectance(p.x() - e, p.y() + e);
    EXPECT_NE(a, b);
    EXPECT_EQ(a, tex.Reflectance(p.x() - e, p.y() - e));
    EXPECT_EQ(b, tex.Reflectance(p.x() + e, p.y() - e));
  }
}

}  // namespace
}  // namespace eurocalib::synthetic
