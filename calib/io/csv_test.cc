#include "calib/io/csv.h"

#include <filesystem>

#include <gtest/gtest.h>

#include "calib/io/test_util.h"

namespace eurocalib::io {
namespace {

namespace fs = std::filesystem;
using testing::ReadText;
using testing::ScratchDir;
using testing::WriteText;

TEST(Csv, ShippedImuWithCrlfParsesToInt64Nanoseconds) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const TimedTable t = ReadTimedTable(data + "/euroc/cam_april/mav0/imu0/data.csv", CsvKind::kImu);
  ASSERT_EQ(t.t_ns.size(), 5u);
  EXPECT_EQ(t.t_ns[0], 1403709371847836928LL);  // not representable as a double
  EXPECT_EQ(t.values.cols(), 6);
  EXPECT_DOUBLE_EQ(t.values(0, 3), 9.594172583333334);
  EXPECT_EQ(t.line[0], 2);
}

TEST(Csv, ShippedGroundTruthHeaderWithSpaces) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const TimedTable t = ReadTimedTable(
      data + "/euroc/V1_01_easy_excerpt/mav0/state_groundtruth_estimate0/data.csv", CsvKind::kGroundTruth);
  EXPECT_EQ(t.values.cols(), 16);
  EXPECT_GT(t.t_ns.size(), 900u);
  EXPECT_DOUBLE_EQ(t.values(0, 3), 0.060514);  // q_w, w first
}

TEST(Csv, RoundTripOfEveryShippedTableKeepsEveryValue) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const std::string dir = ScratchDir("csv_roundtrip");
  struct Case {
    std::string rel;
    CsvKind kind;
  };
  const std::vector<Case> cases = {
      {"/euroc/V2_03_difficult/mav0/vicon0/data.csv", CsvKind::kPose},
      {"/euroc/V2_03_difficult/mav0/imu0/data.csv", CsvKind::kImu},
      {"/euroc/V2_03_difficult/mav0/state_groundtruth_estimate0/data.csv", CsvKind::kGroundTruth},
      {"/euroc/imu_april/mav0/imu0/data.csv", CsvKind::kImu},
      {"/euroc/V1_01_easy_excerpt/mav0/imu0/data.csv", CsvKind::kImu},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.rel);
    const TimedTable a = ReadTimedTable(data + c.rel, c.kind);
    const std::string out = dir + "/t.csv";
    WriteTimedTable(out, c.kind, a.t_ns, a.values);
    const TimedTable b = ReadTimedTable(out, c.kind);
    EXPECT_EQ(a.t_ns, b.t_ns);
    EXPECT_TRUE(a.values == b.values);
  }
  const Detections d = ReadDetectionsCsv(data + "/euroc/imu_april/detections/cam0/detections.csv");
  EXPECT_GT(d.t_ns.size(), 170000u);
  WriteDetectionsCsv(dir + "/d.csv", d);
  const Detections d2 = ReadDetectionsCsv(dir + "/d.csv");
  EXPECT_EQ(d.t_ns, d2.t_ns);
  EXPECT_EQ(d.corner_id, d2.corner_id);
  EXPECT_LT((d.uv - d2.uv).cwiseAbs().maxCoeff(), 5e-7);  // written to 1e-6 px
  fs::remove_all(dir);
}

TEST(Csv, CameraListRoundTrip) {
  EUROCALIB_REQUIRE_SHARED_DATA(data);
  const CameraList a = ReadCameraCsv(data + "/euroc/format_samples/V1_01_easy_excerpt_cam0_data.csv");
  ASSERT_EQ(a.t_ns.size(), 10u);
  EXPECT_EQ(a.filename[0], "1403715273262142976.png");
  const std::string dir = ScratchDir("cam_roundtrip");
  WriteCameraCsv(dir + "/data.csv", a);
  const CameraList b = ReadCameraCsv(dir + "/data.csv");
  EXPECT_EQ(a.t_ns, b.t_ns);
  EXPECT_EQ(a.filename, b.filename);
  fs::remove_all(dir);
}

// A frame listed twice or a step back in time is an error naming the line; with a sink every
// such row is reported and kept (the validator still counts the frames).
TEST(Csv, CameraListTimestampsMustIncrease) {
  const std::string dir = ScratchDir("cam_order");
  const std::string path = dir + "/data.csv";
  WriteText(path, Layout(CsvKind::kCamera).Header() + "\n10,a.png\n20,b.png\n20,c.png\n15,d.png\n30,e.png\n");
  try {
    ReadCameraCsv(path);
    FAIL() << "duplicate timestamp accepted";
  } catch (const FormatError& e) {
    EXPECT_EQ(e.line(), 4);
    EXPECT_EQ(e.message(), "duplicate timestamp 20 (also on line 3)");
    EXPECT_EQ(e.expected(), "strictly increasing timestamps");
  }
  IssueSink sink;
  const CameraList list = ReadCameraCsv(path, &sink);
  EXPECT_EQ(list.t_ns.size(), 5u);
  ASSERT_EQ(sink.issues().size(), 2u);
  EXPECT_EQ(sink.issues()[1].line, 5);
  EXPECT_EQ(sink.issues()[1].message, "timestamp 15 is earlier than the previous row's 20");
  fs::remove_all(dir);
}

TEST(Csv, BadRowsAreReportedWithLineNumbers) {
  const std::string dir = ScratchDir("csv_bad");
  const std::string path = dir + "/data.csv";
  WriteText(path, Layout(CsvKind::kImu).Header() +
                      "\n1,0,0,0,0,0,9.8\n2,0,0,nan,0,0,9.8\n3,0,0,0,0,9.8\n"
                      "4.5,0,0,0,0,0,9.8\n5,0,0,0,0,0,x\n");
  try {
    ReadTimedTable(path, CsvKind::kImu);
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_EQ(e.line(), 3);
  }
  IssueSink sink;
  const TimedTable t = ReadTimedTable(path, CsvKind::kImu, &sink);
  EXPECT_EQ(t.t_ns.size(), 1u);
  ASSERT_EQ(sink.issues().size(), 4u);
  EXPECT_EQ(sink.issues()[0].line, 3);
  EXPECT_EQ(sink.issues()[1].line, 4);
  EXPECT_NE(sink.issues()[1].message.find("6 fields"), std::string::npos) << sink.issues()[1].message;
  EXPECT_EQ(sink.issues()[2].line, 5);
  EXPECT_EQ(sink.issues()[3].line, 6);
  fs::remove_all(dir);
}

TEST(Csv, WrongHeaderColumnIsNamed) {
  const std::string dir = ScratchDir("csv_header");
  WriteText(dir + "/a.csv", "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_q [m]\n1,0,0,0\n");
  try {
    ReadTimedTable(dir + "/a.csv", CsvKind::kPosition);
    FAIL();
  } catch (const FormatError& e) {
    EXPECT_EQ(e.line(), 1);
    EXPECT_NE(std::string(e.what()).find("p_RS_R_z"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(Csv, ShortHeaderWithMatchingShortRowsIsAnErrorNotACrash) {
  const std::string dir = ScratchDir("csv_short");
  WriteText(dir + "/a.csv", "#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y\n1,0,0,0,0,0\n");
  IssueSink sink;
  const TimedTable t = ReadTimedTable(dir + "/a.csv", CsvKind::kImu, &sink);
  EXPECT_TRUE(t.t_ns.empty());
  ASSERT_EQ(sink.issues().size(), 2u);  // header and row
  EXPECT_EQ(sink.issues()[1].line, 2);
  fs::remove_all(dir);
}

TEST(Csv, DetectionsMustBeSorted) {
  const std::string dir = ScratchDir("det");
  WriteText(dir + "/d.csv", "#timestamp [ns],corner_id,u [px],v [px]\n10,3,1.5,2.5\n10,2,1,1\n");
  EXPECT_THROW(ReadDetectionsCsv(dir + "/d.csv"), FormatError);
  Detections d;
  d.t_ns = {20, 10, 10};
  d.corner_id = {0, 5, 1};
  d.uv.resize(3, 2);
  d.uv << 1, 2, 3, 4, 5, 6;
  WriteDetectionsCsv(dir + "/w.csv", d);  // the writer sorts
  const Detections r = ReadDetectionsCsv(dir + "/w.csv");
  EXPECT_EQ(r.corner_id, (std::vector<int>{1, 5, 0}));
  EXPECT_EQ(r.uv(0, 0), 5.0);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace eurocalib::io
