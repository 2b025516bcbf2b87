// posereg import: a Caffe or ONNX model's weights (read through OpenCV DNN)
// into our model file, for an architecture of data/arch/.
//
//   posereg import --caffe_prototxt=vggm.prototxt --caffe_model=vggm.caffemodel
//                  --arch=data/arch/vggm.json --out=vggm.h5
//                  [--mean=103.939,116.779,123.68] [--channel_order=BGR]
//   posereg import --onnx=model.onnx --arch=... --out=...
//
#include <iostream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "network/importer.h"
#include "network/model_file.h"
#include "network/network.h"

namespace posereg::apps {
namespace {

struct ImportCommandOptions {
  std::string caffe_prototxt;
  std::string caffe_model;
  std::string onnx;
  std::string arch;
  std::string out;
  std::vector<double> mean;
  double scale = 1.0;
  std::string channel_order = "BGR";
  network::ImportOptions::Match match = network::ImportOptions::Match::kAuto;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

bool ParseMatch(const std::string& text, network::ImportOptions::Match* match) {
  using Match = network::ImportOptions::Match;
  if (text == "auto") {
    *match = Match::kAuto;
  } else if (text == "name") {
    *match = Match::kByName;
  } else if (text == "order") {
    *match = Match::kByOrder;
  } else {
    return false;
  }
  return true;
}

const char* MatchName(network::ImportOptions::Match match) {
  using Match = network::ImportOptions::Match;
  switch (match) {
    case Match::kByName:
      return "name";
    case Match::kByOrder:
      return "order";
    default:
      return "auto";
  }
}

void ImportCommandOptions::AddFlags(FlagTable* flags) {
  flags->Add("caffe_prototxt", &caffe_prototxt,
             "Caffe network definition (.prototxt)");
  flags->Add("caffe_model", &caffe_model, "Caffe weights (.caffemodel)");
  flags->Add("onnx", &onnx, "ONNX model (instead of the Caffe pair)");
  flags->Add("arch", &arch, "Our architecture JSON the weights are for");
  flags->Add("out", &out, "Output model file, HDF5");
  flags->Add("mean", &mean,
             "Per-channel input mean stored as preprocessing metadata, "
             "comma-separated in the network's channel order");
  flags->Add("scale", &scale,
             "Input scale stored as metadata: input = (pixel - mean) * "
             "scale");
  flags->Add("channel_order", &channel_order,
             "Channel order of the network input, BGR (Caffe) or RGB");
  AddEnumFlag(flags, "match", &match, ParseMatch, MatchName,
              "auto, name, order",
              "How layers are matched: auto (names, else order), name, order");
}

std::string ImportCommandOptions::Check() const {
  const bool caffe = !caffe_prototxt.empty() || !caffe_model.empty();
  if (caffe == !onnx.empty())
    return "give either --caffe_prototxt and --caffe_model, or --onnx";
  if (caffe && (caffe_prototxt.empty() || caffe_model.empty()))
    return "--caffe_prototxt and --caffe_model go together";
  if (arch.empty()) return "--arch is required";
  if (out.empty()) return "--out is required";
  return "";
}

int RunImport(int argc, char** argv) {
  ImportCommandOptions cmd;
  if (const int status =
          ParseAndCheckCommandOptions("import", argc, argv, &cmd))
    return status;
  const bool caffe = !cmd.caffe_prototxt.empty();
  network::ImportOptions options;
  options.match = cmd.match;
  network::ModelMetadata metadata;
  metadata.preprocessing.mean = cmd.mean;
  std::string error;

  auto net = network::Network::FromFile(cmd.arch, &error);
  if (!net) return Fail(error);
  const network::Shape& input = net->input_shape();
  metadata.has_preprocessing = input.rank() == 3;
  metadata.preprocessing.scale = cmd.scale;
  metadata.preprocessing.channel_order = cmd.channel_order;
  if (input.rank() == 3) {
    metadata.preprocessing.input_height = input[1];
    metadata.preprocessing.input_width = input[2];
  } else if (!cmd.mean.empty()) {
    return Fail("import: --mean is for image networks; " + cmd.arch +
                " has input " + input.ToString());
  }
  metadata.source =
      caffe ? "imported from " + cmd.caffe_model : "imported from " + cmd.onnx;

  network::ImportSummary summary;
  const bool ok =
      caffe
          ? network::ImportCaffe(cmd.caffe_prototxt, cmd.caffe_model, net.get(),
                                 &error, &summary, options)
          : network::ImportOnnx(cmd.onnx, net.get(), &error, &summary, options);
  if (!ok) return Fail(error);
  if (!network::SaveModel(cmd.out, *net, metadata, &error)) return Fail(error);
  if (!Common().quiet) {
    std::cout << "matched " << summary.lines.size() << " layers by "
              << (summary.matched_by_name ? "name" : "order") << ":\n";
    for (const std::string& line : summary.lines)
      std::cout << "  " << line << "\n";
    std::cout << "wrote " << cmd.out << " (" << net->num_parameters()
              << " parameters, architecture '" << net->spec().name << "')"
              << std::endl;
  }
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    80, "import", "Import Caffe or ONNX weights into a posereg model file",
    "posereg import --caffe_prototxt=P --caffe_model=M | --onnx=F "
    "--arch=ARCH.json --out=MODEL.h5 [--mean=B,G,R] [--scale=S] "
    "[--channel_order=BGR|RGB] [--match=auto|name|order]\n"
    "(--arch, --out, --mean, --scale, --channel_order and --match are the "
    "--import_* flags below)",
    RunImport);

}  // namespace posereg::apps
