#include "src/eval/detection_ground_truth.h"

namespace posereg::eval {

bool LoadDetectionSplit(const data::Dataset& dataset, const std::string& split,
                        DetectionSplit* out, std::string* error) {
  *out = DetectionSplit();
  out->split = split;
  std::vector<int> records;
  if (!data::ResolveSplit(dataset, split, &records, error)) return false;
  for (int r : records) {
    const data::Record& record = dataset.records[r];
    if (out->images.count(record.image_id)) continue;
    const int cls = r < static_cast<int>(dataset.record_class.size())
                        ? dataset.record_class[r]
                        : -1;
    // ListSamples' image path without the image root
    // (docs/dataset_layout.md).
    DetectionImage image;
    image.relative_path = dataset.images_root.empty() || cls < 0
                              ? record.filename
                              : "Images/" +
                                    std::string(data::Pascal3dClasses()[cls]) +
                                    "_" + record.source + "/" + record.filename;
    image.width = record.width;
    image.height = record.height;
    out->images[record.image_id] = image;
  }

  data::SampleFilter filter;  // no object rule: every object of the class
  filter.splits = {split};
  filter.require_viewpoint = false;
  filter.allow_coarse_fallback = true;
  std::vector<data::ObjectSample> objects;
  if (!data::ListSamples(dataset, filter, &objects, error)) return false;
  for (const data::ObjectSample& o : objects) {
    DetectionGroundTruth gt;
    gt.image_id = o.image_id;
    gt.class_id = o.class_id;
    gt.box = {o.bbox[0], o.bbox[1], o.bbox[2], o.bbox[3]};
    gt.difficult = o.difficult;
    gt.has_viewpoint = o.view.source != data::ViewSource::kNone;
    gt.azimuth_deg = o.view.azimuth;
    gt.elevation_deg = o.view.elevation;
    gt.theta_deg = o.view.theta;
    if (gt.difficult) {
      ++out->num_difficult;
    } else if (!gt.has_viewpoint) {
      ++out->num_without_viewpoint;
    }
    out->ground_truth.push_back(gt);
  }
  return true;
}

}  // namespace posereg::eval
