#include "network/architecture.h"

#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include "network/kernels.h"

namespace posereg::network {
namespace {

using nlohmann::json;

struct TypeName {
  LayerType type;
  const char* name;
};
constexpr TypeName kTypeNames[] = {
    {LayerType::kConvolution, "convolution"},
    {LayerType::kInnerProduct, "inner_product"},
    {LayerType::kRelu, "relu"},
    {LayerType::kLrn, "lrn"},
    {LayerType::kMaxPool, "max_pool"},
    {LayerType::kDropout, "dropout"},
    {LayerType::kBatchNorm, "batch_norm"},
    {LayerType::kScaledTanh, "scaled_tanh"},
    {LayerType::kL2Normalize, "l2_normalize"},
};

const char* InitKindName(InitSpec::Kind kind) {
  switch (kind) {
    case InitSpec::Kind::kFanInUniform:
      return "fan_in_uniform";
    case InitSpec::Kind::kGaussian:
      return "gaussian";
    case InitSpec::Kind::kKaimingNormal:
      return "kaiming_normal";
    case InitSpec::Kind::kXavierUniform:
      return "xavier_uniform";
    case InitSpec::Kind::kConstant:
      return "constant";
  }
  return "?";
}

// Reads the fields of one JSON object, remembering which were used so that
// unknown fields can be reported. The first error wins.
class FieldReader {
 public:
  FieldReader(const json& object, std::string context, std::string* error)
      : object_(object), context_(std::move(context)), error_(error) {}

  bool ok() const { return error_->empty(); }

  bool Has(const std::string& key) const { return object_.contains(key); }
  void MarkUsed(const std::string& key) { used_.insert(key); }

  void Fail(const std::string& key, const std::string& what) {
    if (!ok()) return;
    std::ostringstream s;
    s << context_ << ": field '" << key << "' " << what;
    *error_ = s.str();
  }
  void FailValue(const std::string& key, const std::string& expected) {
    Fail(key, "must be " + expected + ", got " + object_.at(key).dump());
  }

  std::string String(const std::string& key, bool required,
                     const std::string& fallback = "") {
    used_.insert(key);
    if (!Has(key)) {
      if (required) Fail(key, "is missing");
      return fallback;
    }
    if (!object_.at(key).is_string()) {
      FailValue(key, "a string");
      return fallback;
    }
    return object_.at(key).get<std::string>();
  }

  int Int(const std::string& key, int fallback, int min_value,
          bool required = false) {
    used_.insert(key);
    if (!Has(key)) {
      if (required) Fail(key, "is missing");
      return fallback;
    }
    const json& v = object_.at(key);
    if (!v.is_number_integer() || v.get<int64_t>() < min_value ||
        v.get<int64_t>() > (int64_t{1} << 30)) {
      FailValue(key, "an integer >= " + std::to_string(min_value));
      return fallback;
    }
    return v.get<int>();
  }

  // An int or [h, w].
  void IntPair(const std::string& key, int fallback, int min_value, int* h,
               int* w, bool required = false) {
    used_.insert(key);
    *h = *w = fallback;
    if (!Has(key)) {
      if (required) Fail(key, "is missing");
      return;
    }
    const json& v = object_.at(key);
    auto valid = [&](const json& e) {
      return e.is_number_integer() && e.get<int64_t>() >= min_value &&
             e.get<int64_t>() <= (int64_t{1} << 30);
    };
    if (valid(v)) {
      *h = *w = v.get<int>();
    } else if (v.is_array() && v.size() == 2 && valid(v[0]) && valid(v[1])) {
      *h = v[0].get<int>();
      *w = v[1].get<int>();
    } else {
      FailValue(key, "an integer >= " + std::to_string(min_value) +
                         " or a pair [h, w] of them");
    }
  }

  double Number(const std::string& key, double fallback, double min_value,
                double max_value) {
    used_.insert(key);
    if (!Has(key)) return fallback;
    const json& v = object_.at(key);
    if (!v.is_number() || !(v.get<double>() >= min_value) ||
        !(v.get<double>() <= max_value)) {
      std::ostringstream range;
      range << "a number in [" << min_value << ", " << max_value << "]";
      FailValue(key, range.str());
      return fallback;
    }
    return v.get<double>();
  }

  bool Bool(const std::string& key, bool fallback) {
    used_.insert(key);
    if (!Has(key)) return fallback;
    if (!object_.at(key).is_boolean()) {
      FailValue(key, "true or false");
      return fallback;
    }
    return object_.at(key).get<bool>();
  }

  InitSpec Init(const std::string& key, InitSpec fallback) {
    used_.insert(key);
    if (!Has(key)) return fallback;
    const json& v = object_.at(key);
    if (!v.is_object()) {
      FailValue(key, "an object like {\"type\": \"gaussian\", \"std\": 0.01}");
      return fallback;
    }
    FieldReader r(v, context_ + ": field '" + key + "'", error_);
    const std::string type = r.String("type", true);
    InitSpec init;
    if (type == "fan_in_uniform") {
      init.kind = InitSpec::Kind::kFanInUniform;
    } else if (type == "gaussian") {
      init.kind = InitSpec::Kind::kGaussian;
      init.value = r.Number("std", 0.01, 0.0, 1e6);
    } else if (type == "kaiming_normal") {
      init.kind = InitSpec::Kind::kKaimingNormal;
    } else if (type == "xavier_uniform") {
      init.kind = InitSpec::Kind::kXavierUniform;
    } else if (type == "constant") {
      init.kind = InitSpec::Kind::kConstant;
      init.value = r.Number("value", 0.0, -1e6, 1e6);
    } else if (ok()) {
      r.FailValue("type",
                  "one of fan_in_uniform, gaussian, kaiming_normal, "
                  "xavier_uniform, constant");
    }
    r.CheckNoUnknownFields();
    return init;
  }

  void CheckNoUnknownFields() {
    if (!ok()) return;
    for (auto it = object_.begin(); it != object_.end(); ++it) {
      if (!used_.count(it.key())) {
        Fail(it.key(), "is not a known field here");
        return;
      }
    }
  }

 private:
  const json& object_;
  std::string context_;
  std::string* error_;
  std::set<std::string> used_;
};

bool ParseLayer(const json& j, const std::string& context, LayerSpec* layer,
                std::string* error) {
  if (!j.is_object()) {
    *error = context + ": must be an object, got " + j.dump();
    return false;
  }
  FieldReader r(j, context, error);
  layer->name = r.String("name", true);
  const std::string type = r.String("type", true);
  if (!r.ok()) return false;
  bool found = false;
  for (const TypeName& t : kTypeNames)
    if (type == t.name) {
      layer->type = t.type;
      found = true;
    }
  if (type == "pi_tanh") {
    layer->type = LayerType::kScaledTanh;
    found = true;
  }
  if (!found) {
    r.FailValue("type",
                "one of convolution, inner_product, relu, lrn, max_pool, "
                "dropout, batch_norm, scaled_tanh, l2_normalize");
    return false;
  }
  switch (layer->type) {
    case LayerType::kConvolution:
      layer->num_output = r.Int("num_output", 0, 1, true);
      r.IntPair("kernel", 1, 1, &layer->kernel_h, &layer->kernel_w, true);
      r.IntPair("stride", 1, 1, &layer->stride_h, &layer->stride_w);
      r.IntPair("pad", 0, 0, &layer->pad_h, &layer->pad_w);
      layer->groups = r.Int("groups", 1, 1);
      layer->bias = r.Bool("bias", true);
      layer->weight_init = r.Init("weight_init", InitSpec());
      layer->bias_init = r.Init("bias_init", InitSpec());
      break;
    case LayerType::kInnerProduct:
      layer->num_output = r.Int("num_output", 0, 1, true);
      layer->bias = r.Bool("bias", true);
      layer->weight_init = r.Init("weight_init", InitSpec());
      layer->bias_init = r.Init("bias_init", InitSpec());
      break;
    case LayerType::kRelu:
      break;
    case LayerType::kLrn:
      layer->local_size = r.Int("local_size", 5, 1);
      layer->alpha = r.Number("alpha", 1e-4, 0.0, 1e6);
      layer->beta = r.Number("beta", 0.75, 0.0, 1e3);
      layer->k = r.Number("k", 1.0, 1e-12, 1e6);
      break;
    case LayerType::kMaxPool: {
      r.IntPair("kernel", 2, 1, &layer->kernel_h, &layer->kernel_w, true);
      r.IntPair("stride", 1, 1, &layer->stride_h, &layer->stride_w);
      r.IntPair("pad", 0, 0, &layer->pad_h, &layer->pad_w);
      const std::string round = r.String("round", false, "ceil");
      if (round == "ceil") {
        layer->ceil_mode = true;
      } else if (round == "floor") {
        layer->ceil_mode = false;
      } else {
        r.FailValue("round", "\"ceil\" or \"floor\"");
      }
      break;
    }
    case LayerType::kDropout:
      layer->ratio = r.Number("ratio", 0.5, 0.0, 0.999999);
      break;
    case LayerType::kBatchNorm:
      layer->momentum = r.Number("momentum", 0.1, 0.0, 1.0);
      layer->epsilon = r.Number("epsilon", 1e-5, 1e-20, 1.0);
      layer->affine = r.Bool("affine", true);
      break;
    case LayerType::kScaledTanh:
      layer->scale = r.Number("scale", kPi, 1e-12, 1e12);
      break;
    case LayerType::kL2Normalize:
      layer->norm_eps = r.Number("eps", 1e-12, 0.0, 1.0);
      break;
  }
  r.CheckNoUnknownFields();
  return r.ok();
}

std::string LayerContext(const ArchitectureSpec& spec, int i) {
  return "layers[" + std::to_string(i) + "] '" + spec.layers[i].name + "'";
}

json InitToJson(const InitSpec& init) {
  json j;
  j["type"] = InitKindName(init.kind);
  if (init.kind == InitSpec::Kind::kGaussian) j["std"] = init.value;
  if (init.kind == InitSpec::Kind::kConstant) j["value"] = init.value;
  return j;
}

json PairToJson(int h, int w) {
  if (h == w) return h;
  return json::array({h, w});
}

}  // namespace

const char* LayerTypeName(LayerType type) {
  for (const TypeName& t : kTypeNames)
    if (t.type == type) return t.name;
  return "?";
}

int ArchitectureSpec::LayerIndex(const std::string& layer_name) const {
  for (size_t i = 0; i < layers.size(); ++i)
    if (layers[i].name == layer_name) return static_cast<int>(i);
  return -1;
}

bool ConvGeometryFor(const LayerSpec& l, const Shape& in, ConvGeometry* g) {
  g->channels = in[0];
  g->height = in[1];
  g->width = in[2];
  g->num_output = l.num_output;
  g->kernel_h = l.kernel_h;
  g->kernel_w = l.kernel_w;
  g->stride_h = l.stride_h;
  g->stride_w = l.stride_w;
  g->pad_h = l.pad_h;
  g->pad_w = l.pad_w;
  g->groups = l.groups;
  return ComputeConvOutput(g);
}

bool PoolGeometryFor(const LayerSpec& l, const Shape& in, PoolGeometry* g) {
  g->channels = in[0];
  g->height = in[1];
  g->width = in[2];
  g->kernel_h = l.kernel_h;
  g->kernel_w = l.kernel_w;
  g->stride_h = l.stride_h;
  g->stride_w = l.stride_w;
  g->pad_h = l.pad_h;
  g->pad_w = l.pad_w;
  g->ceil_mode = l.ceil_mode;
  return ComputePoolOutput(g);
}

bool InferShapes(const ArchitectureSpec& spec, std::vector<Shape>* outputs,
                 std::string* error) {
  outputs->clear();
  Shape in = spec.input_shape;
  for (size_t i = 0; i < spec.layers.size(); ++i) {
    const LayerSpec& l = spec.layers[i];
    const std::string ctx = LayerContext(spec, static_cast<int>(i));
    auto fail = [&](const std::string& msg) {
      *error = ctx + " (" + LayerTypeName(l.type) + "): " + msg +
               " (input shape " + in.ToString() + ")";
      return false;
    };
    Shape out = in;
    switch (l.type) {
      case LayerType::kConvolution: {
        if (in.rank() != 3) return fail("needs a [C, H, W] input");
        if (in[0] % l.groups != 0 || l.num_output % l.groups != 0)
          return fail("groups " + std::to_string(l.groups) +
                      " must divide the input channels and num_output");
        ConvGeometry g;
        if (!ConvGeometryFor(l, in, &g))
          return fail("kernel does not fit in the padded input");
        out = Shape{l.num_output, g.out_height, g.out_width};
        break;
      }
      case LayerType::kInnerProduct:
        out = Shape{l.num_output};
        break;
      case LayerType::kRelu:
      case LayerType::kDropout:
      case LayerType::kScaledTanh:
        break;
      case LayerType::kLrn:
        if (in.rank() != 3) return fail("needs a [C, H, W] input");
        break;
      case LayerType::kMaxPool: {
        if (in.rank() != 3) return fail("needs a [C, H, W] input");
        PoolGeometry g;
        if (!PoolGeometryFor(l, in, &g))
          return fail("no pooling window fits (or pad >= kernel)");
        out = Shape{in[0], g.out_height, g.out_width};
        break;
      }
      case LayerType::kBatchNorm:
        if (in.rank() != 1 && in.rank() != 3)
          return fail("needs a [C] or [C, H, W] input");
        break;
      case LayerType::kL2Normalize:
        if (in.rank() != 1) return fail("needs a [D] input");
        break;
    }
    outputs->push_back(out);
    in = out;
  }
  return true;
}

bool ParseArchitecture(const json& j, const std::string& source,
                       ArchitectureSpec* spec, std::string* error) {
  error->clear();
  *spec = ArchitectureSpec();
  if (!j.is_object()) {
    *error = source + ": the architecture must be a JSON object";
    return false;
  }
  FieldReader r(j, source, error);
  spec->name = r.String("name", true);
  if (!r.ok()) return false;
  spec->seed = static_cast<uint64_t>(r.Int("seed", 0, 0));
  if (!r.ok()) return false;
  if (!j.contains("input") || !j.at("input").is_array() ||
      j.at("input").empty() || j.at("input").size() > 3) {
    r.Fail("input",
           "must be the per-sample shape, e.g. [3, 224, 224] or [4096], got " +
               (j.contains("input") ? j.at("input").dump() : "nothing"));
    return false;
  }
  std::vector<int> dims;
  for (const json& d : j.at("input")) {
    if (!d.is_number_integer() || d.get<int64_t>() <= 0 ||
        d.get<int64_t>() > (int64_t{1} << 30)) {
      r.Fail("input",
             "must hold positive integers, got " + j.at("input").dump());
      return false;
    }
    dims.push_back(d.get<int>());
  }
  r.MarkUsed("input");
  spec->input_shape = Shape::FromVector(dims);
  if (!j.contains("layers") || !j.at("layers").is_array() ||
      j.at("layers").empty()) {
    r.Fail("layers", "must be a non-empty array of layer objects");
    return false;
  }
  r.MarkUsed("layers");
  r.CheckNoUnknownFields();
  if (!r.ok()) return false;
  std::set<std::string> names;
  const json& layers = j.at("layers");
  for (size_t i = 0; i < layers.size(); ++i) {
    LayerSpec layer;
    std::string ctx = source + ": layers[" + std::to_string(i) + "]";
    if (layers[i].is_object() && layers[i].contains("name") &&
        layers[i]["name"].is_string())
      ctx += " '" + layers[i]["name"].get<std::string>() + "'";
    if (!ParseLayer(layers[i], ctx, &layer, error)) return false;
    if (layer.name.empty() || !names.insert(layer.name).second) {
      *error = ctx + ": layer names must be non-empty and unique";
      return false;
    }
    spec->layers.push_back(layer);
  }
  std::vector<Shape> shapes;
  if (!InferShapes(*spec, &shapes, error)) {
    *error = source + ": " + *error;
    return false;
  }
  return true;
}

bool ParseArchitectureString(const std::string& text, const std::string& source,
                             ArchitectureSpec* spec, std::string* error) {
  json j = json::parse(text, nullptr, /*allow_exceptions=*/false,
                       /*ignore_comments=*/true);
  if (j.is_discarded()) {
    *error = source + ": not valid JSON";
    return false;
  }
  return ParseArchitecture(j, source, spec, error);
}

bool LoadArchitecture(const std::string& path, ArchitectureSpec* spec,
                      std::string* error) {
  std::ifstream in(path);
  if (!in) {
    *error = path + ": cannot open architecture file";
    return false;
  }
  std::stringstream text;
  text << in.rdbuf();
  return ParseArchitectureString(text.str(), path, spec, error);
}

json ArchitectureToJson(const ArchitectureSpec& spec) {
  json j;
  j["name"] = spec.name;
  j["input"] = spec.input_shape.ToVector();
  j["seed"] = spec.seed;
  json layers = json::array();
  for (const LayerSpec& l : spec.layers) {
    json o;
    o["name"] = l.name;
    o["type"] = LayerTypeName(l.type);
    switch (l.type) {
      case LayerType::kConvolution:
        o["kernel"] = PairToJson(l.kernel_h, l.kernel_w);
        o["stride"] = PairToJson(l.stride_h, l.stride_w);
        o["pad"] = PairToJson(l.pad_h, l.pad_w);
        o["groups"] = l.groups;
        [[fallthrough]];
      case LayerType::kInnerProduct:
        o["num_output"] = l.num_output;
        o["bias"] = l.bias;
        o["weight_init"] = InitToJson(l.weight_init);
        o["bias_init"] = InitToJson(l.bias_init);
        break;
      case LayerType::kRelu:
        break;
      case LayerType::kLrn:
        o["local_size"] = l.local_size;
        o["alpha"] = l.alpha;
        o["beta"] = l.beta;
        o["k"] = l.k;
        break;
      case LayerType::kMaxPool:
        o["kernel"] = PairToJson(l.kernel_h, l.kernel_w);
        o["stride"] = PairToJson(l.stride_h, l.stride_w);
        o["pad"] = PairToJson(l.pad_h, l.pad_w);
        o["round"] = l.ceil_mode ? "ceil" : "floor";
        break;
      case LayerType::kDropout:
        o["ratio"] = l.ratio;
        break;
      case LayerType::kBatchNorm:
        o["momentum"] = l.momentum;
        o["epsilon"] = l.epsilon;
        o["affine"] = l.affine;
        break;
      case LayerType::kScaledTanh:
        o["scale"] = l.scale;
        break;
      case LayerType::kL2Normalize:
        o["eps"] = l.norm_eps;
        break;
    }
    layers.push_back(o);
  }
  j["layers"] = layers;
  return j;
}

bool CutArchitecture(const ArchitectureSpec& spec,
                     const std::string& last_layer, ArchitectureSpec* cut,
                     std::string* error) {
  const int index = spec.LayerIndex(last_layer);
  if (index < 0) {
    std::string names;
    for (const LayerSpec& l : spec.layers) names += " " + l.name;
    *error = spec.name + ": no layer named '" + last_layer +
             "' (layers:" + names + ")";
    return false;
  }
  *cut = spec;
  cut->layers.resize(index + 1);
  return true;
}

int PoseOutputDim(PoseOutput output) {
  switch (output) {
    case PoseOutput::kAxisAngle:
      return 3;
    case PoseOutput::kQuaternion:
      return 4;
    case PoseOutput::kSixD:
      return 6;
    case PoseOutput::kSvd:
      return 9;
    case PoseOutput::kScores:
      return 0;
  }
  return 0;
}

ArchitectureSpec PoseHeadSpec(const PoseHeadOptions& options) {
  CHECK_GT(options.input_dim, 0);
  ArchitectureSpec spec;
  spec.name = options.name;
  spec.input_shape = Shape{options.input_dim};
  spec.seed = options.seed;
  auto fc = [&](const std::string& name, int n) {
    LayerSpec l;
    l.name = name;
    l.type = LayerType::kInnerProduct;
    l.num_output = n;
    l.weight_init = options.weight_init;
    spec.layers.push_back(l);
  };
  for (size_t i = 0; i < options.hidden.size(); ++i) {
    CHECK_GT(options.hidden[i], 0);
    const std::string id = std::to_string(i + 1);
    fc("fc" + id, options.hidden[i]);
    if (options.batch_norm) {
      LayerSpec bn;
      bn.name = "bn" + id;
      bn.type = LayerType::kBatchNorm;
      bn.momentum = options.bn_momentum;
      bn.epsilon = options.bn_epsilon;
      spec.layers.push_back(bn);
    }
    LayerSpec relu;
    relu.name = "relu" + id;
    relu.type = LayerType::kRelu;
    spec.layers.push_back(relu);
    if (options.dropout > 0) {
      LayerSpec drop;
      drop.name = "dropout" + id;
      drop.type = LayerType::kDropout;
      drop.ratio = options.dropout;
      spec.layers.push_back(drop);
    }
  }
  if (options.output == PoseOutput::kScores) CHECK_GT(options.num_scores, 0);
  fc("fc_out", options.output == PoseOutput::kScores
                   ? options.num_scores
                   : PoseOutputDim(options.output));
  LayerSpec out;
  out.name = "pose";
  if (options.output == PoseOutput::kAxisAngle) {
    out.type = LayerType::kScaledTanh;
    out.scale = kPi;
  } else if (options.output == PoseOutput::kQuaternion) {
    out.type = LayerType::kL2Normalize;
  } else {
    return spec;  // linear outputs
  }
  spec.layers.push_back(out);
  return spec;
}

}  // namespace posereg::network
