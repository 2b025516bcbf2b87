// File-level round trip: render a tiny dataset, read it back with the
// PASCAL3D+ reader (src/data/pascal3d_reader.h), and check that every
// annotation equals what was rendered and agrees with the pixels.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "src/data/pascal3d_reader.h"
#include "src/data/pascal3d_writer.h"
#include "src/render/background.h"
#include "src/render/dataset_generator.h"
#include "src/render/procedural_cad.h"
#include "src/render/rasterizer.h"
#include "src/render/synthesizer.h"
#include "tests/fixtures/scoped_temp_dir.h"

namespace posereg::render {
namespace {

namespace fs = std::filesystem;

RenderDatasetOptions TinyOptions(const std::string& out) {
  RenderDatasetOptions o;
  o.out_dir = out;
  o.images_per_class = 3;
  o.cad_per_class = 8;
  o.seed = 7;
  o.split = "val";
  o.show_progress = false;
  o.threads = 2;
  o.synth.width = o.synth.height = 160;
  o.synth.truncation_probability = 0.4;
  o.synth.occlusion_probability = 0.4;
  return o;
}

double IoU(const cv::Mat& a, const cv::Mat& b) {
  int inter = 0, uni = 0;
  for (int i = 0; i < a.rows; ++i)
    for (int j = 0; j < a.cols; ++j) {
      const bool x = a.at<uint8_t>(i, j) > 0, y = b.at<uint8_t>(i, j) > 0;
      inter += x && y;
      uni += x || y;
    }
  return uni ? static_cast<double>(inter) / uni : 1.0;
}

TEST(RenderRoundTrip, AnnotationsMatchRenderAndPixels) {
  const test_util::ScopedTempDir temp_dir("posereg_render_roundtrip");
  const std::string out = temp_dir.File("dataset");
  const RenderDatasetOptions o = TinyOptions(out);
  RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(RenderDataset(o, &stats, &error)) << error;
  EXPECT_EQ(stats.rendered, 36);

  // The expected samples, rendered again in memory from the same plan.
  std::vector<RenderJob> jobs;
  ASSERT_TRUE(PlanRenderJobs(o, &jobs, &error)) << error;
  std::vector<std::vector<Mesh>> cad(12);
  for (int c = 0; c < 12; ++c)
    cad[c] = MakeCadSet(c, o.cad_per_class, o.cad_seed);
  BackgroundSource backgrounds;
  const Synthesizer synth(cad, &backgrounds, o.synth);

  const data::Pascal3dLayout layout{out};
  int truncated = 0, occluded = 0, checked = 0;
  for (int c = 0; c < 12; ++c) {
    const std::string cls = data::Pascal3dClasses()[c];
    std::vector<std::string> ids;
    ASSERT_TRUE(data::ReadImageSet(layout.ImageSetPath(cls + "_imagenet_val"),
                                   &ids, &error))
        << error;
    ASSERT_EQ(ids.size(), 3u) << cls;
    std::vector<data::CadModel> models;
    ASSERT_TRUE(data::ReadCadMat(layout.CadMatPath(cls), cls, &models, &error))
        << error;
    ASSERT_EQ(models.size(), 8u);
    for (size_t k = 0; k < models.size(); ++k) {
      // The .mat and .off copies agree with the generator's meshes.
      data::CadModel off;
      ASSERT_TRUE(data::ReadCadOff(layout.CadOffPath(cls, k + 1), &off, &error))
          << error;
      const data::CadModel expected = cad[c][k].ToCadModel();
      ASSERT_EQ(models[k].faces, expected.faces);
      ASSERT_EQ(off.faces, expected.faces);
      ASSERT_TRUE(models[k].vertices.isApprox(expected.vertices, 1e-15));
      ASSERT_TRUE(off.vertices.isApprox(expected.vertices, 1e-7));
    }
    for (const std::string& id : ids) {
      const RenderJob* job = nullptr;
      for (const auto& j : jobs)
        if (j.class_id == c && j.id == id) job = &j;
      ASSERT_NE(job, nullptr) << id;
      const SynthSample want = synth.Render(c, job->pose, job->sample_seed);

      data::Record record;
      ASSERT_TRUE(data::ReadRecordFile(
          layout.AnnotationPath(cls, "imagenet", id), &record, &error))
          << error;
      EXPECT_EQ(record.filename, id + ".jpg");
      EXPECT_EQ(record.width, 160);
      EXPECT_EQ(record.height, 160);
      EXPECT_EQ(record.depth, 3);
      ASSERT_EQ(record.objects.size(), 1u);
      const data::Object& got = record.objects[0];
      EXPECT_EQ(got.class_name, cls);
      EXPECT_EQ(got.cad_index, want.object.cad_index);
      EXPECT_EQ(got.bbox, want.object.bbox);
      EXPECT_EQ(got.truncated, want.object.truncated);
      EXPECT_EQ(got.occluded, want.object.occluded);
      EXPECT_FALSE(got.difficult);
      ASSERT_TRUE(got.viewpoint.has_value());
      const data::Viewpoint& v = *got.viewpoint;
      // The annotation is the canonical pose of a symmetric object
      // (AnnotatedPose); the IoU check below shows that it still explains
      // the rendered pixels.
      EXPECT_EQ(v.azimuth, job->label_pose.azimuth);
      EXPECT_EQ(v.elevation, job->label_pose.elevation);
      EXPECT_EQ(v.theta, job->label_pose.theta);
      EXPECT_EQ(v.distance, want.object.viewpoint->distance);
      EXPECT_EQ(v.px, want.object.viewpoint->px);
      EXPECT_EQ(v.py, want.object.viewpoint->py);
      EXPECT_EQ(v.viewport, 3000);
      EXPECT_EQ(v.focal, 1);
      EXPECT_GT(v.distance, 0);

      // Pixels: the image decodes at the recorded size; the CAD read from
      // the file, rasterised at the annotated viewpoint (mask mode), covers
      // the rendered mask.
      const cv::Mat image =
          cv::imread(layout.ImagePath(cls, "imagenet", record.filename));
      ASSERT_EQ(image.cols, 160);
      ASSERT_EQ(image.rows, 160);
      const cv::Mat mask =
          cv::imread(out + "/Masks/" + cls + "_imagenet/" + id + ".png",
                     cv::IMREAD_GRAYSCALE);
      ASSERT_FALSE(mask.empty());
      ASSERT_GE(got.cad_index, 1);
      const Mesh mesh = MeshFromCad(models[got.cad_index - 1]);
      const cv::Mat projected =
          RenderMask(mesh, Synthesizer::ViewFromAnnotation(v, 160, 160));
      EXPECT_GE(IoU(projected, mask), 0.97) << cls << " " << id;
      // The anti-aliased render agrees with it too: its coverage >= 1/2
      // silhouette (thin parts such as spokes differ most, so bulky
      // classes only).
      if (c == 4 || c == 5 || c == 9 || c == 11) {
        RenderView view = Synthesizer::ViewFromAnnotation(v, 160, 160);
        Rasterizer aa;
        aa.Rasterize(mesh, view, 2);
        EXPECT_GE(IoU(aa.Mask(), mask), 0.9) << cls << " " << id;
      }
      // The box is the mask's box; clipped boxes are flagged truncated.
      std::array<double, 4> box;
      ASSERT_TRUE(MaskBox(mask, &box));
      EXPECT_EQ(box, got.bbox);
      const bool touches_border =
          box[0] == 1 || box[1] == 1 || box[2] == 160 || box[3] == 160;
      if (touches_border) {
        EXPECT_TRUE(got.truncated) << cls << " " << id;
      }
      // Occluded exactly when the hidden part of the mask is large enough.
      int hidden = 0, total = 0;
      for (int i = 0; i < mask.rows; ++i)
        for (int j = 0; j < mask.cols; ++j) {
          hidden += mask.at<uint8_t>(i, j) == 128;
          total += mask.at<uint8_t>(i, j) > 0;
        }
      EXPECT_EQ(got.occluded, hidden >= o.synth.occlusion_flag_fraction * total)
          << cls << " " << id;
      truncated += got.truncated;
      occluded += got.occluded;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 36);
  // With probability 0.4 each, both flags occur in 36 samples.
  EXPECT_GT(truncated, 0);
  EXPECT_GT(occluded, 0);
}

TEST(RenderRoundTrip, TruncationFlagFollowsProjectedCad) {
  // Without truncation or occlusion every object is inside the image and
  // nothing is flagged; with truncation always on, most are flagged.
  std::vector<std::vector<Mesh>> cad(12);
  cad[5] = MakeCadSet(5, 8, 1);
  BackgroundSource backgrounds;
  SynthOptions plain;
  plain.width = plain.height = 128;
  SynthOptions cut = plain;
  cut.truncation_probability = 1;
  const Synthesizer a(cad, &backgrounds, plain), b(cad, &backgrounds, cut);
  int flagged = 0;
  for (int k = 0; k < 10; ++k) {
    const PoseDegrees pose{36.0 * k, 10, 0};
    const SynthSample s = a.Render(5, pose, 100 + k);
    EXPECT_FALSE(s.object.truncated);
    EXPECT_FALSE(s.object.occluded);
    EXPECT_GT(s.object.bbox[0], 1);
    EXPECT_LT(s.object.bbox[2], 128);
    const SynthSample t = b.Render(5, pose, 100 + k);
    flagged += t.object.truncated;
    const std::array<double, 4>& box = t.object.bbox;
    if (box[0] == 1 || box[1] == 1 || box[2] == 128 || box[3] == 128) {
      EXPECT_TRUE(t.object.truncated);
    }
  }
  EXPECT_GE(flagged, 8);
}

TEST(RenderRoundTrip, ResumeKeepsExistingAndRejectsOtherCad) {
  const test_util::ScopedTempDir temp_dir("posereg_render_resume");
  const std::string out = temp_dir.File("dataset");
  RenderDatasetOptions o = TinyOptions(out);
  o.classes = {3};
  RenderDatasetStats stats;
  std::string error;
  ASSERT_TRUE(RenderDataset(o, &stats, &error)) << error;
  EXPECT_EQ(stats.rendered, 3);
  o.images_per_class = 5;
  ASSERT_TRUE(RenderDataset(o, &stats, &error)) << error;
  EXPECT_EQ(stats.skipped, 3);
  EXPECT_EQ(stats.rendered, 2);
  std::vector<std::string> ids;
  ASSERT_TRUE(data::ReadImageSet(out + "/Image_sets/bottle_imagenet_val.txt",
                                 &ids, &error));
  EXPECT_EQ(ids.size(), 5u);
  o.cad_seed = 99;
  EXPECT_FALSE(RenderDataset(o, &stats, &error));
  EXPECT_NE(error.find("cad_seed"), std::string::npos) << error;
}

}  // namespace
}  // namespace posereg::render
