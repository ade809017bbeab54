#include "io/json.h"

#include <gtest/gtest.h>

#include "io/trajectory.h"

namespace aeromosaic {
namespace {

TEST(Json, WriterEscapesAndParserReadsBack) {
  JsonWriter w;
  w.begin_object().key("a\"b").value("line\nbreak\x01").key("n").value(1.5).key("l").begin_array()
      .value(1).null().value(true).end_array().end_object();
  JsonValue v;
  ASSERT_TRUE(parse_json(w.str(), v)) << w.str();
  EXPECT_EQ(v.find("a\"b")->string, "line\nbreak\x01");
  EXPECT_EQ(v.find("n")->number, 1.5);
  EXPECT_EQ(v.find("l")->array.size(), 3u);
}

TEST(Json, MalformedInputIsRejectedNotCrashed) {
  JsonValue v;
  std::string err;
  for (const char* bad : {"", "{", "[1,]", "{\"a\":}", "\"\\u12\"", "01", "1e", "nul", "{} x", "\"\\ud800\"",
                          "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]]]]]]]]"
                          "]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]"}) {
    EXPECT_FALSE(parse_json(bad, v, &err)) << bad;
    EXPECT_FALSE(err.empty());
  }
}

TEST(Trajectory, LineRoundTripsWithRequiredKeys) {
  FrameResult r;
  r.frame = 7;
  r.status = FrameStatus::Ok;
  r.keyframe = true;
  r.segment = 1;
  r.ref = 3;
  r.matches = 120;
  r.inliers = 99;
  r.H_ref(0, 2) = 12.5;
  r.H_world(1, 2) = -4.25;
  r.model = Model::Similarity;
  const TrajectoryRecord t = make_record(r, 33333333);
  const std::string line = to_json_line(t);
  for (const char* k : {"\"model\":\"similarity\"", "\"frame\":7", "\"pts\":33333333", "\"status\":\"ok\"", "\"keyframe\":true",
                        "\"segment\":1", "\"ref\":3", "\"matches\":120", "\"inliers\":99", "\"H_ref\":[",
                        "\"H_world\":["})
    EXPECT_NE(line.find(k), std::string::npos) << k << " in " << line;
  TrajectoryRecord back;
  std::string err;
  ASSERT_TRUE(parse_trajectory_line(line, back, &err)) << err;
  EXPECT_EQ(back.frame, 7);
  EXPECT_EQ((*back.H_ref)[2], 12.5);
  EXPECT_EQ((*back.H_world)[5], -4.25);

  r.status = FrameStatus::Lost;
  const std::string lost = to_json_line(make_record(r, std::nullopt));
  EXPECT_NE(lost.find("\"pts\":null"), std::string::npos);
  EXPECT_NE(lost.find("\"H_ref\":null"), std::string::npos);
  ASSERT_TRUE(parse_trajectory_line(lost, back, &err)) << err;
  EXPECT_FALSE(back.H_world.has_value());
}

TEST(Trajectory, BadLinesAreReported) {
  TrajectoryRecord r;
  std::string err;
  EXPECT_FALSE(parse_trajectory_line("{\"frame\":1}", r, &err));
  EXPECT_FALSE(parse_trajectory_line("[]", r, &err));
  EXPECT_FALSE(parse_trajectory_line(
      "{\"frame\":0,\"pts\":null,\"status\":\"ok\",\"keyframe\":false,\"segment\":0,\"ref\":0,"
      "\"matches\":1,\"inliers\":1,\"H_ref\":null,\"H_world\":null}", r, &err))
      << "a registered frame needs its matrices";
  EXPECT_FALSE(parse_trajectory_line(
      "{\"frame\":0.5,\"pts\":null,\"status\":\"lost\",\"keyframe\":false,\"segment\":0,\"ref\":0,"
      "\"matches\":1,\"inliers\":1,\"H_ref\":null,\"H_world\":null}", r, &err));
}

}  // namespace
}  // namespace aeromosaic
