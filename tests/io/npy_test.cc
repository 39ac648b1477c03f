#include "io/npy.h"

#include <gtest/gtest.h>

#include <cstring>

#include "io/check.h"
#include "tests/test_support.h"

namespace sparsenvs {
namespace {

// Builds a .npy file by hand, from the format specification rather than from our writer.
std::string HandMadeNpy(int major, const std::string& dict, const std::string& payload) {
  std::string header = dict;
  const size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + header.size() + 1) % 16 != 0) header += ' ';
  header += '\n';
  std::string out = "\x93NUMPY";
  out += static_cast<char>(major);
  out += '\0';
  if (major == 1) {
    out += static_cast<char>(header.size() & 0xff);
    out += static_cast<char>(header.size() >> 8);
  } else {
    for (int i = 0; i < 4; ++i) out += static_cast<char>((header.size() >> (8 * i)) & 0xff);
  }
  return out + header + payload;
}

template <typename T>
std::string Payload(std::initializer_list<T> values) {
  std::string s(values.size() * sizeof(T), '\0');
  size_t i = 0;
  for (T v : values) std::memcpy(&s[sizeof(T) * i++], &v, sizeof(T));
  return s;
}

TEST(NpyTest, ReadsVersion1Float64) {
  const auto bytes = HandMadeNpy(1, "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }", Payload<double>({1, 2, 3, 4, 5, 6.5}));
  const NpyArray a = ParseNpy(bytes, "x.npy");
  EXPECT_EQ(a.dtype, NpyDtype::kFloat64);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.at(1, 2), 6.5);
  EXPECT_EQ(a.at(0, 1), 2);
}

TEST(NpyTest, ReadsVersion2Float32AndOneDimension) {
  const auto bytes = HandMadeNpy(2, "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }", Payload<float>({0.25f, -1.5f, 3e10f}));
  const NpyArray a = ParseNpy(bytes, "x.npy");
  EXPECT_EQ(a.dtype, NpyDtype::kFloat32);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{3}));
  EXPECT_EQ(a.data[2], static_cast<double>(3e10f));
  // float32 -> double -> float32 keeps every bit, and the 1-D shape is spelled "(3,)".
  const std::string written = SerializeNpy(a);
  EXPECT_NE(written.find("'shape': (3,)"), std::string::npos);
  EXPECT_EQ(written.substr(written.size() - 12), Payload<float>({0.25f, -1.5f, 3e10f}));
}

TEST(NpyTest, WritesNumpysHeaderLayout) {
  NpyArray a;
  a.shape = {20, 17};
  a.data.assign(340, 0.0);
  const std::string bytes = SerializeNpy(a);
  // numpy's own header for this array: magic, version 1.0, a dict padded with spaces to 16 bytes.
  const std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (20, 17), }";
  ASSERT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
  EXPECT_EQ(bytes.substr(10, dict.size()), dict);
  const size_t header_len = static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
  EXPECT_EQ((10 + header_len) % 16, 0u);
  EXPECT_EQ(bytes[10 + header_len - 1], '\n');
  EXPECT_EQ(bytes.size(), 10 + header_len + 340 * 8);
}

// `what` says which defect the bytes have; the error must name the file.
void ExpectRejected(const std::string& bytes, const std::string& what) {
  testing::TempDir dir;
  const auto path = dir / "bad file.npy";
  testing::WriteBytes(path, bytes);
  SCOPED_TRACE(what);
  testing::ExpectError([&] { ReadNpy(path); }, "bad file.npy");
}

TEST(NpyTest, RejectsBadFilesWithTheirName) {
  const std::string good_dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (2,), }";
  const std::string payload = Payload<double>({1, 2});
  ExpectRejected("", "empty file");
  ExpectRejected("PK\x03\x04 not numpy at all", "bad magic");
  ExpectRejected(HandMadeNpy(3, good_dict, payload), "version 3");
  ExpectRejected(HandMadeNpy(1, "{'descr': '<f8', 'fortran_order': True, 'shape': (2,), }", payload), "Fortran order");
  ExpectRejected(HandMadeNpy(1, "{'descr': '<i8', 'fortran_order': False, 'shape': (2,), }", payload), "int64");
  ExpectRejected(HandMadeNpy(1, "{'descr': '>f8', 'fortran_order': False, 'shape': (2,), }", payload), "big endian");
  ExpectRejected(HandMadeNpy(1, "{'descr': '<f8', 'fortran_order': False, }", payload), "no shape");
  ExpectRejected(HandMadeNpy(1, "{'descr': '<f8', 'fortran_order': False, 'shape': (2, x), }", payload), "bad shape");
  ExpectRejected(HandMadeNpy(1, good_dict, payload.substr(0, 15)), "truncated data");
  ExpectRejected(HandMadeNpy(1, good_dict, payload + "extra"), "trailing bytes");
  ExpectRejected(HandMadeNpy(1, good_dict, payload).substr(0, 30), "truncated header");
  ExpectRejected(HandMadeNpy(1, "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999, 2), }", payload), "absurd shape");
}

TEST(NpyTest, MissingFileIsAnErrorNamingIt) {
  try {
    ReadNpy("/nonexistent/poses_bounds.npy");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/poses_bounds.npy"), std::string::npos);
  }
}

}  // namespace
}  // namespace sparsenvs
