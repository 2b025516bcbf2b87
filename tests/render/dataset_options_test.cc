// RenderDatasetOptions::Check names the offending field by its name in the
// struct (the render command maps it to its flag), never a flag.
#include <gtest/gtest.h>

#include "src/render/dataset_generator.h"

namespace posereg::render {
namespace {

TEST(RenderDatasetOptionsCheckTest, NamesTheField) {
  RenderDatasetOptions o;
  o.out_dir = "out";
  EXPECT_TRUE(o.Check().ok()) << o.Check().Message();
  RenderDatasetOptions bad = o;
  bad.out_dir.clear();
  EXPECT_EQ(bad.Check().Message(), "out_dir: required");
  bad = o;
  bad.jpeg_quality = 0;
  EXPECT_EQ(bad.Check().field, "jpeg_quality");
  EXPECT_EQ(bad.Check().Message(), "jpeg_quality: must be in [1, 100]");
  bad = o;
  bad.classes = {12};
  EXPECT_EQ(bad.Check().Message(), "classes: unknown class id 12");
  // The synthesizer's settings, by their names in SynthOptions.
  bad = o;
  bad.synth.supersample = 9;
  EXPECT_EQ(bad.Check().field, "supersample");
  EXPECT_EQ(bad.Check().Message(), "supersample must be in [1, 4], got 9");
  bad = o;
  bad.synth.truncation_probability = 2;
  EXPECT_EQ(bad.Check().Message(),
            "truncation_probability must be in [0, 1], got 2");
}

}  // namespace
}  // namespace posereg::render
