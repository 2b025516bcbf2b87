#include "cost_functions/head_objective.h"

#include <ceres/normal_prior.h>
#include <glog/logging.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <type_traits>

namespace posereg::cost_functions {
namespace {

// rho(s) = sqrt(s + d^2) - d: a smooth stand-in for the angle sqrt(s).
class AngleLoss : public ceres::LossFunction {
 public:
  explicit AngleLoss(double d) : d_(d) {}
  void Evaluate(double s, double rho[3]) const override {
    const double root = std::sqrt(s + d_ * d_);
    rho[0] = root - d_;
    rho[1] = 0.5 / root;
    rho[2] = -0.25 / (root * root * root);
  }

 private:
  double d_;
};

}  // namespace

bool HeadLoss::Parse(const std::string& text, HeadLoss* loss,
                     std::string* error) {
  HeadLoss out;
  if (text == "mse") {
    out.kind = Kind::kMse;
  } else if (text == "geodesic") {
    out.kind = Kind::kGeodesic;
  } else if (text.rfind("log", 0) == 0) {
    out.kind = Kind::kLogRobust;
    out.robust = Robust::kNone;
    std::string rest = text.size() > 3 && text[3] == ':' ? text.substr(4) : "";
    if (text.size() > 3 && text[3] != ':') {
      *error = "unknown loss '" + text + "'";
      return false;
    }
    std::string robust = rest.substr(0, rest.find(':'));
    if (rest.find(':') != std::string::npos) {
      char* end = nullptr;
      const std::string scale = rest.substr(rest.find(':') + 1);
      out.scale = std::strtod(scale.c_str(), &end);
      if (end == scale.c_str() || *end != '\0' || !(out.scale > 0)) {
        *error = "loss '" + text + "': scale '" + scale +
                 "' is not a positive number";
        return false;
      }
    } else {
      out.scale = robust == "angle" ? 1e-3 : 0.1;
    }
    if (robust.empty() || robust == "none") {
      out.robust = Robust::kNone;
    } else if (robust == "angle") {
      out.robust = Robust::kAngle;
    } else if (robust == "huber") {
      out.robust = Robust::kHuber;
    } else if (robust == "cauchy") {
      out.robust = Robust::kCauchy;
    } else if (robust == "softlone") {
      out.robust = Robust::kSoftLOne;
    } else {
      *error = "loss '" + text + "': unknown robust function '" + robust +
               "' (none, angle, huber, cauchy, softlone)";
      return false;
    }
  } else {
    *error =
        "unknown loss '" + text +
        "' (mse, geodesic, log[:none|angle|huber|cauchy|softlone[:scale]])";
    return false;
  }
  *loss = out;
  return true;
}

std::string HeadLoss::ToString() const {
  switch (kind) {
    case Kind::kMse:
      return "mse";
    case Kind::kGeodesic:
      return "geodesic";
    case Kind::kLogRobust:
      break;
  }
  const char* names[] = {"none", "angle", "huber", "cauchy", "softlone"};
  return std::string("log:") + names[static_cast<int>(robust)] + ":" +
         std::to_string(scale);
}

void RobustRho(HeadLoss::Robust robust, double a, double s, double* rho,
               double* drho) {
  switch (robust) {
    case HeadLoss::Robust::kNone:
      *rho = s;
      *drho = 1;
      return;
    case HeadLoss::Robust::kAngle: {
      const double root = std::sqrt(s + a * a);
      *rho = root - a;
      *drho = 0.5 / root;
      return;
    }
    case HeadLoss::Robust::kHuber:
      if (s <= a * a) {
        *rho = s;
        *drho = 1;
      } else {
        const double r = std::sqrt(s);
        *rho = 2 * a * r - a * a;
        *drho = a / r;
      }
      return;
    case HeadLoss::Robust::kCauchy:
      *rho = a * a * std::log1p(s / (a * a));
      *drho = 1 / (1 + s / (a * a));
      return;
    case HeadLoss::Robust::kSoftLOne: {
      const double t = std::sqrt(1 + s / (a * a));
      *rho = 2 * a * a * (t - 1);
      *drho = 1 / t;
      return;
    }
  }
}

ceres::LossFunction* MakeCeresLoss(HeadLoss::Robust robust, double scale) {
  switch (robust) {
    case HeadLoss::Robust::kNone:
      return nullptr;
    case HeadLoss::Robust::kAngle:
      return new AngleLoss(scale);
    case HeadLoss::Robust::kHuber:
      return new ceres::HuberLoss(scale);
    case HeadLoss::Robust::kCauchy:
      return new ceres::CauchyLoss(scale);
    case HeadLoss::Robust::kSoftLOne:
      return new ceres::SoftLOneLoss(scale);
  }
  return nullptr;
}

double HeadSampleLoss(RotationParam param, const HeadLoss& loss,
                      const double* output, const RotationTarget& target,
                      double* gradient) {
  const int m = NumOutputs(param);
  switch (loss.kind) {
    case HeadLoss::Kind::kMse:
      return PoseLossAndGradient(param, PoseLoss::kMse, output, target,
                                 gradient);
    case HeadLoss::Kind::kGeodesic:
      return PoseLossAndGradient(param, PoseLoss::kGeodesic, output, target,
                                 gradient);
    case HeadLoss::Kind::kLogRobust: {
      CHECK(!HasOwnTrainingLoss(param))
          << RotationParamName(param)
          << " heads train with their own loss, not a log loss";
      double r[3], jacobian[3 * kMaxRegressionOutputs];
      LogResidualAndJacobian(param, output, target, r, jacobian);
      const double s = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
      double rho, drho;
      RobustRho(loss.robust, loss.scale, s, &rho, &drho);
      if (gradient) {
        // d rho(|r|^2) / do = rho'(s) 2 J^T r.
        for (int j = 0; j < m; ++j) {
          double g = 0;
          for (int i = 0; i < 3; ++i) g += jacobian[i * m + j] * r[i];
          gradient[j] = 2 * drho * g;
        }
      }
      return rho;
    }
  }
  return 0;
}

template <typename T>
HeadObjectiveT<T>::HeadObjectiveT(network::NetworkT<T>* head,
                                  RotationParam param, const HeadData* data,
                                  int chunk_size)
    : head_(head), param_(param), data_(data), chunk_size_(chunk_size) {
  CHECK_EQ(head_->output_shape().NumElements(), NumOutputs(param))
      << "head output size does not match the representation";
  CHECK_EQ(head_->input_shape().NumElements(), data_->feature_dim)
      << "head input size does not match the features";
  const int max_rows =
      static_cast<int>(std::min<int64_t>(chunk_size_, data_->num_samples));
  head_->Reserve(max_rows);
  sample_losses_.reserve(max_rows);
  if constexpr (!std::is_same_v<T, float>) {
    input_ = network::TensorT<T>(
        network::Shape{max_rows, static_cast<int>(data_->feature_dim)});
  }
}

template <typename T>
double HeadObjectiveT<T>::Evaluate(const HeadLoss& loss,
                                   std::vector<T>* gradient) {
  const int64_t n = data_->num_samples;
  const int64_t d = data_->feature_dim;
  const int m = NumOutputs(param_);
  CHECK_GT(n, 0);
  head_->SetTraining(true);
  if (gradient) {
    gradient->assign(head_->num_parameters(), T(0));
  }
  double total = 0;
  for (int64_t begin = 0; begin < n; begin += chunk_size_) {
    const int rows =
        static_cast<int>(std::min<int64_t>(chunk_size_, n - begin));
    const network::Shape chunk_shape{rows, static_cast<int>(d)};
    const float* rows_begin = data_->features + begin * d;
    network::TensorT<T> input;
    if constexpr (std::is_same_v<T, float>) {
      input = network::TensorT<T>::View(rows_begin, chunk_shape);
    } else {
      for (int64_t k = 0; k < rows * d; ++k) input_.data()[k] = rows_begin[k];
      input = network::TensorT<T>::View(input_.data(), chunk_shape);
    }
    const network::TensorT<T>& output = head_->Forward(input);
    if (grad_output_.size() < output.size() ||
        grad_output_.shape() != output.shape()) {
      grad_output_ = network::TensorT<T>(output.shape());
    }
    // Per-sample losses summed in order afterwards: an OpenMP reduction
    // combines the threads' partial sums in arrival order, which would make
    // the cost (and the line search that reads it) vary from run to run.
    sample_losses_.resize(rows);
#pragma omp parallel for schedule(static)
    for (int i = 0; i < rows; ++i) {
      double o[kMaxOutputs], g[kMaxOutputs];
      for (int j = 0; j < m; ++j) o[j] = output.data()[i * m + j];
      sample_losses_[i] = HeadSampleLoss(
          param_, loss, o, data_->targets[begin + i], gradient ? g : nullptr);
      if (gradient) {
        for (int j = 0; j < m; ++j)
          grad_output_.data()[i * m + j] = static_cast<T>(g[j] / n);
      }
    }
    for (int i = 0; i < rows; ++i) total += sample_losses_[i];
    if (gradient) {
      head_->Backward(grad_output_);
      const T* g = head_->flat_gradients().data();
      T* acc = gradient->data();
      const int64_t p = head_->num_parameters();
      for (int64_t k = 0; k < p; ++k) acc[k] += g[k];
    }
  }
  return total / n;
}

template <typename T>
std::vector<std::pair<int64_t, int64_t>> PenalisedRanges(
    network::NetworkT<T>& head) {
  std::vector<std::pair<int64_t, int64_t>> ranges;
  const T* flat = head.flat_parameters().data();
  for (network::ParameterT<T>* parameter : head.parameters()) {
    if (!IsPenalised(*parameter)) continue;
    const int64_t begin = parameter->value.data() - flat;
    ranges.emplace_back(begin, begin + parameter->value.size());
  }
  return ranges;
}

template <typename T>
HeadFirstOrderFunctionT<T>::HeadFirstOrderFunctionT(
    HeadObjectiveT<T>* objective, HeadLoss loss, double l2)
    : objective_(objective), loss_(loss), l2_(l2) {
  CHECK_GE(l2, 0.0);
  if (l2_ > 0) penalised_ = PenalisedRanges(*objective_->head());
}

template <typename T>
bool HeadFirstOrderFunctionT<T>::Evaluate(const double* parameters,
                                          double* cost,
                                          double* gradient) const {
  network::NetworkT<T>* head = objective_->head();
  T* values = head->flat_parameters().data();
  const int64_t p = objective_->num_parameters();
  for (int64_t k = 0; k < p; ++k) values[k] = static_cast<T>(parameters[k]);
  *cost = objective_->Evaluate(loss_, gradient ? &gradient_ : nullptr);
  ++evaluations_;
  if (!std::isfinite(*cost)) return false;
  if (gradient) {
    for (int64_t k = 0; k < p; ++k) gradient[k] = gradient_[k];
  }
  // The L2 term in double, on the solver's own parameters.
  double squares = 0;
  for (const auto& [begin, end] : penalised_) {
    for (int64_t k = begin; k < end; ++k) {
      squares += parameters[k] * parameters[k];
      if (gradient) gradient[k] += l2_ * parameters[k];
    }
  }
  *cost += 0.5 * l2_ * squares;
  return true;
}

network::PoseOutput PoseOutputOf(RotationParam param) {
  switch (param) {
    case RotationParam::kAxisAngle:
      return network::PoseOutput::kAxisAngle;
    case RotationParam::kQuaternion:
      return network::PoseOutput::kQuaternion;
    case RotationParam::kSixD:
      return network::PoseOutput::kSixD;
    case RotationParam::kSvd:
    case RotationParam::kMatrixFisher:  // 9 linear outputs, as SVD's
      return network::PoseOutput::kSvd;
    case RotationParam::kBins24:
    case RotationParam::kBins360:
    case RotationParam::kBinDelta24:  // scores and deltas, all linear
      return network::PoseOutput::kScores;
  }
  return network::PoseOutput::kAxisAngle;
}

void AddOutputLayerRidge(ceres::Problem* problem, double* weights, int size,
                         int64_t num_samples, double lambda) {
  if (!(lambda > 0)) return;
  // ceres::NormalPrior: r = A (x - b) with A = sqrt(n lambda) I, b = 0.
  const ceres::Matrix a = std::sqrt(static_cast<double>(num_samples) * lambda) *
                          ceres::Matrix::Identity(size, size);
  problem->AddResidualBlock(
      new ceres::NormalPrior(a, ceres::Vector::Zero(size)), nullptr, weights);
}

template class HeadObjectiveT<float>;
template class HeadObjectiveT<double>;
template std::vector<std::pair<int64_t, int64_t>> PenalisedRanges(
    network::NetworkT<float>& head);
template std::vector<std::pair<int64_t, int64_t>> PenalisedRanges(
    network::NetworkT<double>& head);
template class HeadFirstOrderFunctionT<float>;
template class HeadFirstOrderFunctionT<double>;

OutputLayerCost::OutputLayerCost(RotationParam param, double tanh_scale,
                                 const float* hidden, int hidden_dim,
                                 const RotationTarget* target)
    : param_(param),
      tanh_scale_(tanh_scale),
      hidden_(hidden),
      hidden_dim_(hidden_dim),
      outputs_(NumOutputs(param)),
      target_(target) {
  CHECK(!HasOwnTrainingLoss(param))
      << RotationParamName(param)
      << " heads train with their own loss, not a Log residual";
  set_num_residuals(3);
  mutable_parameter_block_sizes()->push_back(outputs_ * hidden_dim_);
  mutable_parameter_block_sizes()->push_back(outputs_);
}

bool OutputLayerCost::Evaluate(double const* const* parameters,
                               double* residuals, double** jacobians) const {
  const double* W = parameters[0];
  const double* b = parameters[1];
  double o[kMaxRegressionOutputs] = {}, dody[kMaxRegressionOutputs];
  for (int k = 0; k < outputs_; ++k) {
    double acc = b[k];
    const double* row = W + k * hidden_dim_;
    for (int j = 0; j < hidden_dim_; ++j) acc += row[j] * hidden_[j];
    if (param_ == RotationParam::kAxisAngle) {
      const double t = std::tanh(acc);
      o[k] = tanh_scale_ * t;
      dody[k] = tanh_scale_ * (1 - t * t);
    } else {
      // Linear outputs (the quaternion's scale drops out of the residual).
      o[k] = acc;
      dody[k] = 1;
    }
  }
  double jacobian_o[3 * kMaxRegressionOutputs];
  LogResidualAndJacobian(param_, o, *target_, residuals, jacobian_o);
  if (jacobians == nullptr) return true;
  // dr/dy = dr/do diag(do/dy).
  double jacobian_y[3 * kMaxRegressionOutputs];
  for (int i = 0; i < 3; ++i) {
    for (int k = 0; k < outputs_; ++k) {
      jacobian_y[i * outputs_ + k] = jacobian_o[i * outputs_ + k] * dody[k];
    }
  }
  if (jacobians[0]) {
    const int cols = outputs_ * hidden_dim_;
    for (int i = 0; i < 3; ++i) {
      double* row = jacobians[0] + i * cols;
      for (int k = 0; k < outputs_; ++k) {
        const double g = jacobian_y[i * outputs_ + k];
        for (int j = 0; j < hidden_dim_; ++j)
          row[k * hidden_dim_ + j] = g * hidden_[j];
      }
    }
  }
  if (jacobians[1]) {
    std::memcpy(jacobians[1], jacobian_y, sizeof(double) * 3 * outputs_);
  }
  return true;
}

}  // namespace posereg::cost_functions
