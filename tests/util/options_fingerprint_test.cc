#include "src/util/options_fingerprint.h"

#include <gtest/gtest.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace posereg::util {
namespace {

struct ToyOptions {
  int epochs = 3;
  std::string log = "run.log";
  nlohmann::json ToJson() const { return {{"epochs", epochs}, {"log", log}}; }
  static const std::vector<std::string>& NonResultFields() {
    static const std::vector<std::string> fields = {"log"};
    return fields;
  }
};

// A field added to ToJson() is part of the fingerprint without any other
// change: nothing else lists the fields that count.
struct ToyOptionsWithNewField : ToyOptions {
  double new_field = 0.5;
  nlohmann::json ToJson() const {
    nlohmann::json j = ToyOptions::ToJson();
    j["new_field"] = new_field;
    return j;
  }
};

TEST(ResultFingerprintTest, IsToJsonWithoutTheNonResultFields) {
  ToyOptions o;
  EXPECT_EQ(ResultFingerprint(o), (nlohmann::json{{"epochs", 3}}));
  ToyOptions other_log = o;
  other_log.log = "elsewhere.log";
  EXPECT_EQ(ResultFingerprint(other_log), ResultFingerprint(o));
  ToyOptions other_epochs = o;
  other_epochs.epochs = 4;
  EXPECT_NE(ResultFingerprint(other_epochs), ResultFingerprint(o));
}

TEST(ResultFingerprintTest, AFieldAddedToToJsonChangesIt) {
  ToyOptionsWithNewField a, b;
  EXPECT_EQ(ResultFingerprint(a), ResultFingerprint(b));
  b.new_field = 0.25;
  EXPECT_NE(ResultFingerprint(a), ResultFingerprint(b));
  EXPECT_EQ(FirstDifference(ResultFingerprint(a), ResultFingerprint(b)),
            "new_field = 0.5 there, 0.25 now");
}

TEST(WithoutFieldsTest, AStaleListIsAnError) {
  EXPECT_THROW(WithoutFields({{"a", 1}}, {"b"}), std::logic_error);
}

TEST(FirstDifferenceTest, NamesTheFirstKeyThatDiffers) {
  const nlohmann::json stored = {{"a", 1}, {"b", "x"}, {"gone", true}};
  EXPECT_EQ(FirstDifference(stored, stored), "");
  EXPECT_EQ(FirstDifference(stored, {{"a", 2}, {"b", "y"}, {"gone", true}}),
            "a = 1 there, 2 now");
  EXPECT_EQ(FirstDifference(stored,
                            {{"a", 1}, {"b", "x"}, {"gone", true}, {"new", 0}}),
            "new (not stored)");
  EXPECT_EQ(FirstDifference(stored, {{"a", 1}, {"b", "x"}}),
            "gone (no longer a setting)");
}

}  // namespace
}  // namespace posereg::util
