#include "src/util/hdf5_file.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include "tests/fixtures/scoped_temp_dir.h"
namespace posereg::util {
namespace {

TEST(HdfFileTest, WholeDatasetsRoundTrip) {
  const test_util::ScopedTempDir dir("hdf5_file");
  const std::string path = dir.File("roundtrip.h5");
  {
    HdfFile f(path, HdfFile::Mode::kCreate);
    const std::vector<float> a = {1.5f, -2.f, 3.25f, 4.f, 5.f, 6.f};
    const std::vector<double> b = {0.1, 0.2, 0.3};
    const std::vector<int32_t> c = {7, -8};
    f.Write("/group/a", {2, 3}, a.data());
    f.Write("/b", {3}, b.data());
    f.Write("/c", {2}, c.data());
    f.WriteStrings("/names", {"car", "", "diningtable"});
    f.SetAttribute("/", "format", std::string("posereg.test"));
    f.SetAttribute("/", "version", int64_t{3});
    f.SetAttribute("/group/a", "scale", 0.5);
  }
  HdfFile f(path, HdfFile::Mode::kRead);
  std::vector<int64_t> shape;
  EXPECT_EQ(f.ReadFloat("/group/a", &shape),
            (std::vector<float>{1.5f, -2.f, 3.25f, 4.f, 5.f, 6.f}));
  EXPECT_EQ(shape, (std::vector<int64_t>{2, 3}));
  // Stored double read as float and int read as double: converted by value.
  EXPECT_FLOAT_EQ(f.ReadFloat("/b", nullptr)[1], 0.2f);
  EXPECT_EQ(f.ReadDouble("/c", nullptr)[1], -8.0);
  EXPECT_EQ(f.ReadStrings("/names"),
            (std::vector<std::string>{"car", "", "diningtable"}));
  EXPECT_EQ(f.GetStringAttribute("/", "format"), "posereg.test");
  EXPECT_EQ(f.GetIntAttribute("/", "version"), 3);
  EXPECT_EQ(f.GetDoubleAttribute("/group/a", "scale"), 0.5);
  EXPECT_TRUE(f.Exists("/group/a"));
  EXPECT_FALSE(f.Exists("/group/missing/x"));
}

// The same content written a few seconds apart gives the same bytes (no
// HDF5 object modification times), so fingerprints of files survive
// rewrites.
TEST(HdfFileTest, SameContentWrittenLaterGivesTheSameBytes) {
  auto write = [](const std::string& path) {
    HdfFile f(path, HdfFile::Mode::kCreate);
    const std::vector<float> a = {1.5f, -2.f, 3.25f};
    f.Write("/group/a", {3}, a.data());
    f.CreateExtendable("/rows", HdfType::kFloat32, {2}, 4);
    f.CreateExtendableStrings("/ids", 4);
    f.SetAttribute("/", "format", std::string("posereg.test"));
  };
  auto bytes = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  const test_util::ScopedTempDir dir("hdf5_file");
  const std::string first = dir.File("untimed_a.h5"),
                    second = dir.File("untimed_b.h5");
  write(first);
  ::sleep(2);  // HDF5 stores times in whole seconds
  write(second);
  const std::string a = bytes(first), b = bytes(second);
  EXPECT_FALSE(a.empty());
  EXPECT_TRUE(a == b) << "the two files differ";
}

TEST(HdfFileTest, ExtendableDatasetsAppendAndResize) {
  const test_util::ScopedTempDir dir("hdf5_file");
  const std::string path = dir.File("extend.h5");
  {
    HdfFile f(path, HdfFile::Mode::kCreate);
    f.CreateExtendable("/features", HdfType::kFloat16, {4}, 2);
    f.CreateExtendable("/ids", HdfType::kInt32, {}, 2);
    f.CreateExtendableStrings("/sample_ids", 2);
    for (int chunk = 0; chunk < 3; ++chunk) {
      std::vector<float> rows(3 * 4);
      for (size_t i = 0; i < rows.size(); ++i)
        rows[i] = 0.25f * (chunk * 12 + i);
      std::vector<int32_t> ids = {chunk, chunk, chunk};
      f.AppendRows("/features", 3, rows.data(), HdfType::kFloat16);
      f.AppendRows("/ids", 3, ids.data(), HdfType::kInt32);
      f.AppendStrings("/sample_ids", {"s" + std::to_string(chunk), "t", "u"});
    }
    f.ResizeRows("/ids", 7);
  }
  HdfFile f(path, HdfFile::Mode::kRead);
  std::vector<int64_t> shape;
  const std::vector<float> features = f.ReadFloat("/features", &shape);
  ASSERT_EQ(shape, (std::vector<int64_t>{9, 4}));
  // Multiples of 0.25 up to 9 are exact in half precision.
  for (size_t i = 0; i < features.size(); ++i)
    EXPECT_EQ(features[i], 0.25f * i);
  EXPECT_EQ(f.Shape("/ids"), (std::vector<int64_t>{7}));
  EXPECT_EQ(f.ReadStrings("/sample_ids")[6], "s2");
  std::vector<float> rows(2 * 4);
  f.ReadRowsFloat("/features", 4, 2, rows.data());
  EXPECT_EQ(rows[0], 0.25f * 16);
  EXPECT_THROW(f.ReadRowsFloat("/features", 8, 2, rows.data()), HdfError);
}

TEST(HdfFileTest, ErrorsNameTheFileAndObject) {
  const test_util::ScopedTempDir dir("hdf5_file");
  const std::string path = dir.File("errors.h5");
  {
    HdfFile f(path, HdfFile::Mode::kCreate);
    f.WriteStrings("/s", {"x"});
  }
  HdfFile f(path, HdfFile::Mode::kRead);
  try {
    f.ReadFloat("/nope", nullptr);
    FAIL() << "expected HdfError";
  } catch (const HdfError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("/nope"), std::string::npos);
  }
  EXPECT_THROW(f.ReadFloat("/s", nullptr),
               HdfError);  // strings are not numbers
  EXPECT_THROW(f.GetIntAttribute("/", "version"),
               HdfError);  // missing attribute
}

TEST(HdfFileTest, TruncatedAndForeignFilesAreRejected) {
  const test_util::ScopedTempDir dir("hdf5_file");
  const std::string path = dir.File("truncated.h5");
  {
    HdfFile f(path, HdfFile::Mode::kCreate);
    std::vector<float> big(100000, 1.f);
    f.Write("/x", {100000}, big.data());
  }
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out << bytes.substr(0, 1000);
  }
  EXPECT_THROW(
      {
        HdfFile f(path, HdfFile::Mode::kRead);
        f.ReadFloat("/x", nullptr);
      },
      HdfError);
  {
    std::ofstream out(path, std::ios::trunc);
    out << "this is a text file\n";
  }
  EXPECT_FALSE(IsHdf5File(path));
  EXPECT_THROW(HdfFile(path, HdfFile::Mode::kRead), HdfError);
}

}  // namespace
}  // namespace posereg::util
