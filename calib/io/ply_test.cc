#include "calib/io/ply.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "calib/io/test_util.h"

namespace eurocalib::io {
namespace {

TEST(Ply, AsciiRoundTripKeepsPropertiesAndValues) {
  const std::string dir = testing::ScratchDir("ply");
  testing::WriteText(
      dir + "/in.ply",
      "ply\r\nformat ascii 1.0\r\ncomment made by Leica scanner\r\nelement vertex 2\r\n"
      "property float x\r\nproperty float y\r\nproperty float z\r\nproperty uchar intensity\r\n"
      "element face 0\r\nproperty list uchar int vertex_indices\r\nend_header\r\n"
      "1.5 -2 3e-3 200\r\n0 0 0 0\r\n");
  const PointCloud a = ReadPly(dir + "/in.ply");
  ASSERT_EQ(a.vertices.rows(), 2);
  EXPECT_EQ(a.property_names.back(), "intensity");
  EXPECT_EQ(a.vertices(0, 2), 3e-3);
  WritePly(dir + "/out.ply", a);
  const PointCloud b = ReadPly(dir + "/out.ply");
  EXPECT_TRUE(a.vertices == b.vertices);
  EXPECT_EQ(a.comments, b.comments);
  std::filesystem::remove_all(dir);
}

TEST(Ply, TruncatedAndBinaryFilesFail) {
  const std::string dir = testing::ScratchDir("ply_bad");
  testing::WriteText(dir + "/t.ply",
                     "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n1 2 3\n");
  EXPECT_THROW(ReadPly(dir + "/t.ply"), FormatError);
  testing::WriteText(dir + "/b.ply", "ply\nformat binary_little_endian 1.0\nend_header\n");
  EXPECT_THROW(ReadPly(dir + "/b.ply"), FormatError);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace eurocalib::io
