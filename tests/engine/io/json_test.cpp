#include "io/json.h"

#include <cstdio>
#include <fstream>
#include <limits>
#include <string>

#include <gtest/gtest.h>
#include <unistd.h>

#include "io/trajectory.h"

namespace aeromosaic {
namespace {

TEST(Json, WriterEscapesAndParserReadsBack) {
  Json j;
  j["a\"b"] = "line\nbreak\x01";
  j["n"] = 1.5;
  j["l"] = Json::array({1, nullptr, true});
  j["inf"] = std::numeric_limits<double>::infinity();
  const std::string text = dump_json(j);
  EXPECT_EQ(text, "{\"a\\\"b\":\"line\\nbreak\\u0001\",\"n\":1.5,\"l\":[1,null,true],\"inf\":null}");
  Json v;
  ASSERT_TRUE(parse_json(text, v)) << text;
  EXPECT_EQ(v["a\"b"], "line\nbreak\x01");
  EXPECT_EQ(v["n"].get<double>(), 1.5);
  EXPECT_EQ(v["l"].size(), 3u);
  EXPECT_TRUE(v["inf"].is_null()) << "non-finite numbers are written as null";
}

// Numbers go out in their shortest form that reads back to the same double.
TEST(Json, NumbersRoundTripExactly) {
  for (double d : {0.1, 1.0 / 3.0, -28.906, 1e-300, 6.02214076e23, 0.83, 5e-324, 1.7976931348623157e308}) {
    Json v;
    ASSERT_TRUE(parse_json(dump_json(Json(d)), v)) << d;
    EXPECT_EQ(v.get<double>(), d) << dump_json(Json(d));
  }
  EXPECT_EQ(dump_json(Json(0.83)), "0.83");
  EXPECT_EQ(dump_json(Json(std::int64_t(1) << 62)), "4611686018427387904");
}

TEST(Json, MalformedInputIsRejectedNotCrashed) {
  Json v;
  for (const char* bad : {"", "{", "[1,]", "{\"a\":}", "\"\\u12\"", "01", "1e", "nul", "{} x", "\"\\ud800\"",
                          "[1e400]", "// c\n1", "{\"a\":1,}", "\"\x01\"", "\"\xff\"", "NaN", "[.5]", "+1"}) {
    JsonError err;
    EXPECT_FALSE(parse_json(bad, v, &err)) << bad;
    EXPECT_FALSE(err.what.empty()) << bad;
    EXPECT_TRUE(v.is_null()) << bad;
  }
}

TEST(Json, NestingIsBounded) {
  const auto nested = [](int depth) { return std::string(std::size_t(depth), '[') + std::string(std::size_t(depth), ']'); };
  Json v;
  JsonError err;
  EXPECT_TRUE(parse_json(nested(kJsonMaxDepth), v, &err)) << err.what;
  EXPECT_FALSE(parse_json(nested(kJsonMaxDepth + 1), v, &err));
  EXPECT_NE(err.what.find("deeper"), std::string::npos) << err.what;
  EXPECT_FALSE(parse_json(nested(100000), v, &err)) << "deep input is refused, not recursed into";
}

TEST(Json, ErrorsSayWhere) {
  Json v;
  JsonError err;
  ASSERT_FALSE(parse_json("{\"a\": 1,\n \"b\": tru}", v, &err));
  EXPECT_EQ(err.line, 2u);
  EXPECT_EQ(err.column, 10u) << "where the parser stopped: the } after tru; " << err.what;
  EXPECT_EQ(err.what.find("[json.exception"), std::string::npos) << err.what;
  EXPECT_NE(err.what.find("tru"), std::string::npos) << err.what;

  const std::string path = ::testing::TempDir() + "aeromosaic-json-" + std::to_string(::getpid()) + ".json";
  {
    std::ofstream out(path);
    out << "{\"width\": 640,\n \"scale\": 0,5}\n";
  }
  try {
    read_json_file(path);
    ADD_FAILURE() << "a comma-decimal number read as JSON";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind(path + ":2:", 0), 0u) << e.what();
  }
  std::remove(path.c_str());
  EXPECT_THROW(read_json_file(path), std::runtime_error);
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
  EXPECT_FALSE(parse_trajectory_line("{\"frame\":1,\"rms\":0,83}", r, &err));
  EXPECT_EQ(err.rfind("not JSON at column ", 0), 0u) << err;
  try {
    parse_trajectory("\n{\"frame\":1,\"rms\":0,83}\n", "t.jsonl");
    ADD_FAILURE() << "a comma-decimal number read";
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("t.jsonl:2: not JSON at column ", 0), 0u) << e.what();
  }
  EXPECT_FALSE(parse_trajectory_line(
      "{\"frame\":0.5,\"pts\":null,\"status\":\"lost\",\"keyframe\":false,\"segment\":0,\"ref\":0,"
      "\"matches\":1,\"inliers\":1,\"H_ref\":null,\"H_world\":null}", r, &err));
}

}  // namespace
}  // namespace aeromosaic
