// Declarative network architectures: a named, sequential list of layers read
// from JSON (format documented in docs/network.md, examples in data/arch/).
//
//   ArchitectureSpec spec;
//   std::string error;
//   if (!LoadArchitecture("data/arch/vggm.json", &spec, &error)) -> one line
//   ArchitectureSpec features;  CutArchitecture(spec, "fc6", &features, ...)
//   PoseHeadSpec(options) builds a pose head's architecture in code.
//
// Parsing validates every field (unknown fields are errors, so typos are
// caught) and runs shape inference, so a spec that parses can be built.
#ifndef POSEREG_NETWORK_ARCHITECTURE_H_
#define POSEREG_NETWORK_ARCHITECTURE_H_

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "network/kernels.h"
#include "network/tensor.h"

namespace posereg::network {

constexpr double kPi = 3.14159265358979323846;

enum class LayerType {
  kConvolution,
  kInnerProduct,
  kRelu,
  kLrn,
  kMaxPool,
  kDropout,
  kBatchNorm,
  kScaledTanh,   // "scaled_tanh" (alias "pi_tanh"): y = scale * tanh(x)
  kL2Normalize,  // "l2_normalize": rows divided by their norm
};
// JSON names: "convolution", "inner_product", "relu", "lrn", "max_pool",
// "dropout", "batch_norm", "scaled_tanh", "l2_normalize".
const char* LayerTypeName(LayerType type);

// How a parameter tensor is initialised. fan_in = C/groups*kh*kw (conv) or
// K (inner product).
struct InitSpec {
  enum class Kind {
    kFanInUniform,   // "fan_in_uniform": U(-1/sqrt(fan_in), 1/sqrt(fan_in)),
                     // PyTorch's default for Conv2d/Linear weight and bias
    kGaussian,       // "gaussian": N(0, std^2)
    kKaimingNormal,  // "kaiming_normal": N(0, 2/fan_in) (ReLU nets, scratch)
    kXavierUniform,  // "xavier_uniform": U(+-sqrt(6/(fan_in+fan_out)))
    kConstant,       // "constant": value
  };
  Kind kind = Kind::kFanInUniform;
  double value = 0.0;  // std for gaussian, value for constant
};

// One layer. Only the fields of its type are meaningful (and accepted in
// JSON); defaults follow Caffe/PyTorch.
struct LayerSpec {
  std::string name;
  LayerType type = LayerType::kRelu;

  // convolution, inner_product
  int num_output = 0;
  bool bias = true;
  InitSpec weight_init;
  InitSpec bias_init;
  // convolution, max_pool ("kernel", "stride", "pad": int or [h, w])
  int kernel_h = 1, kernel_w = 1;
  int stride_h = 1, stride_w = 1;
  int pad_h = 0, pad_w = 0;
  int groups = 1;         // convolution
  bool ceil_mode = true;  // max_pool "round": "ceil" (Caffe) | "floor"
  // lrn (Caffe defaults)
  int local_size = 5;
  double alpha = 1e-4;
  double beta = 0.75;
  double k = 1.0;
  // dropout
  double ratio = 0.5;
  // batch_norm
  double momentum = 0.1;
  double epsilon = 1e-5;
  bool affine = true;
  // scaled_tanh
  double scale = kPi;
  // l2_normalize
  double norm_eps = 1e-12;
};

struct ArchitectureSpec {
  std::string name;
  Shape input_shape;  // per sample, e.g. [3, 224, 224] or [4096]
  uint64_t seed = 0;  // parameter initialisation seed
  std::vector<LayerSpec> layers;

  // Index of the layer called `name`, or -1.
  int LayerIndex(const std::string& name) const;
};

// Parses and validates (fields, values, shapes). `source` names the input in
// error messages (a file name). On failure returns false and sets *error to
// one line naming source, layer and field.
bool ParseArchitecture(const nlohmann::json& json, const std::string& source,
                       ArchitectureSpec* spec, std::string* error);
bool ParseArchitectureString(const std::string& text, const std::string& source,
                             ArchitectureSpec* spec, std::string* error);
bool LoadArchitecture(const std::string& path, ArchitectureSpec* spec,
                      std::string* error);
// The inverse of ParseArchitecture (every field written explicitly), e.g. to
// store the architecture beside the weights in a model file.
nlohmann::json ArchitectureToJson(const ArchitectureSpec& spec);

// Kernel geometry of a convolution / max-pool layer for a per-sample input
// shape [C, H, W]; out_height/out_width are filled in, and the functions
// return false when no window fits (shape inference reports that).
bool ConvGeometryFor(const LayerSpec& layer, const Shape& input,
                     ConvGeometry* g);
bool PoolGeometryFor(const LayerSpec& layer, const Shape& input,
                     PoolGeometry* g);

// Per-sample output shape of every layer (outputs[i] for layers[i]).
bool InferShapes(const ArchitectureSpec& spec, std::vector<Shape>* outputs,
                 std::string* error);

// The layers up to and including `last_layer` (e.g. "pool5", "fc6").
bool CutArchitecture(const ArchitectureSpec& spec,
                     const std::string& last_layer, ArchitectureSpec* cut,
                     std::string* error);

// ---------------------------------------------------------------------------
// Pose heads. A head is its own small sequential network on a feature vector:
//   for each hidden size h:  fc<i> (h) -> bn<i> -> relu<i>
//   then fc_out (3, 4, 6 or 9) -> pose (scaled_tanh pi, or l2_normalize;
//   none for the linear 6D and SVD outputs, which fc_out ends)
// e.g. hidden {4096, 500}: [N,4096] -> 4096 -> 500 -> 3.
enum class PoseOutput {
  kAxisAngle,  // 3 outputs, pi * tanh: an axis-angle vector of norm <= pi*sqrt3
  kQuaternion,  // 4 outputs, L2-normalised (w, x, y, z)
  kSixD,        // 6 linear outputs (two 3-vectors, Gram-Schmidt downstream)
  kSvd,         // 9 linear outputs (a 3x3 matrix, projected downstream)
  kScores,      // PoseHeadOptions::num_scores linear outputs (class scores)
};
struct PoseHeadOptions {
  std::string name = "pose_head";
  int input_dim = 4096;
  std::vector<int> hidden = {4096, 500};
  PoseOutput output = PoseOutput::kAxisAngle;
  int num_scores = 0;  // with PoseOutput::kScores: the number of outputs
  bool batch_norm = true;
  double bn_momentum = 0.1;
  double bn_epsilon = 1e-5;
  double dropout = 0.0;  // > 0 adds dropout<i> after each relu<i>
  InitSpec weight_init;  // default: PyTorch's fan-in uniform
  uint64_t seed = 0;
};
// Outputs of a fixed-size pose output (3, 4, 6, 9); 0 for kScores, whose
// count is PoseHeadOptions::num_scores.
int PoseOutputDim(PoseOutput output);
ArchitectureSpec PoseHeadSpec(const PoseHeadOptions& options);

}  // namespace posereg::network

#endif  // POSEREG_NETWORK_ARCHITECTURE_H_
