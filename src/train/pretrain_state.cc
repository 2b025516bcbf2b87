#include "src/train/pretrain_state.h"

#include <cstdlib>
#include <sstream>
#include <stdexcept>

#include "network/model_file.h"
#include "src/util/atomic_file.h"
#include "src/util/csv.h"
#include "src/util/hdf5_file.h"
#include "src/util/options_fingerprint.h"

namespace posereg::train {
namespace {

constexpr char kCheckpointFormat[] = "posereg.pretrain_checkpoint";
constexpr int64_t kCheckpointVersion = 1;

// The two histories as tables of numbers: the checkpoint keeps each as a
// [n, columns] double dataset, the log as CSV with these column names and
// number formats (integers print exactly through "%.0f").
struct Column {
  const char* name;
  const char* format;
};

constexpr Column kEpochColumns[] = {
    {"epoch", "%.0f"},          {"steps", "%.0f"},
    {"learning_rate", "%.6g"},  {"train_loss", "%.6f"},
    {"train_accuracy", "%.6f"}, {"val_loss", "%.6f"},
    {"val_accuracy", "%.6f"},   {"val_category_accuracy", "%.6f"},
    {"seconds", "%.2f"},        {"images_per_second", "%.2f"},
    {"render_fraction", "%.4f"}};

constexpr Column kStepColumns[] = {
    {"step", "%.0f"}, {"epoch", "%.0f"},    {"learning_rate", "%.6g"},
    {"loss", "%.6f"}, {"accuracy", "%.6f"}, {"images_per_second", "%.2f"}};

std::vector<double> EpochRow(const PretrainEpochStats& e) {
  return {double(e.epoch),     double(e.steps),         e.learning_rate,
          e.train_loss,        e.train_accuracy,        e.val_loss,
          e.val_accuracy,      e.val_category_accuracy, e.seconds,
          e.images_per_second, e.render_fraction};
}

// The row's columns are the struct's members, in order.
PretrainEpochStats EpochFromRow(const double* r) {
  return {static_cast<int>(r[0]),
          static_cast<int64_t>(r[1]),
          r[2],
          r[3],
          r[4],
          r[5],
          r[6],
          r[7],
          r[8],
          r[9],
          r[10]};
}

std::vector<double> StepRow(const PretrainStepLog& s) {
  return {double(s.step), double(s.epoch), s.learning_rate,
          s.loss,         s.accuracy,      s.images_per_second};
}

PretrainStepLog StepFromRow(const double* r) {
  return {static_cast<int64_t>(r[0]),
          static_cast<int>(r[1]),
          r[2],
          r[3],
          r[4],
          r[5]};
}

// The history as a checkpoint dataset (none when empty).
template <typename Entry, size_t N>
void WriteHistory(const std::vector<Entry>& entries, const Column (&)[N],
                  std::vector<double> (*to_row)(const Entry&),
                  const char* dataset, util::HdfFile* file) {
  if (entries.empty()) return;
  std::vector<double> rows;
  for (const Entry& entry : entries) {
    const std::vector<double> row = to_row(entry);
    rows.insert(rows.end(), row.begin(), row.end());
  }
  file->Write(dataset, {int64_t(entries.size()), int64_t(N)}, rows.data());
}

// Reads it back (absent: empty); false when it has other columns.
template <typename Entry, size_t N>
bool ReadHistory(const util::HdfFile& file, const std::string& path,
                 const char* dataset, const Column (&)[N],
                 Entry (*from_row)(const double*), std::vector<Entry>* entries,
                 std::string* error) {
  entries->clear();
  if (!file.Exists(dataset)) return true;
  std::vector<int64_t> shape;
  const std::vector<double> rows = file.ReadDouble(dataset, &shape);
  if (shape.size() != 2 || shape[1] != int64_t(N)) {
    *error =
        path + ": " + dataset + ": expected " + std::to_string(N) + " columns";
    return false;
  }
  for (int64_t i = 0; i < shape[0]; ++i)
    entries->push_back(from_row(rows.data() + i * N));
  return true;
}

// The history as a CSV log, written atomically.
template <typename Entry, size_t N>
bool WriteHistoryCsv(const std::vector<Entry>& entries,
                     const Column (&columns)[N],
                     std::vector<double> (*to_row)(const Entry&),
                     const std::string& path, std::string* error) {
  std::vector<std::string> names;
  for (const Column& c : columns) names.push_back(c.name);
  util::CsvTable table(names);
  for (const Entry& entry : entries) {
    const std::vector<double> row = to_row(entry);
    std::vector<std::string> fields;
    for (size_t i = 0; i < N; ++i)
      fields.push_back(util::StrFormat(columns[i].format, row[i]));
    table.AddRow(fields);
  }
  return util::WriteFileAtomically(path, table.text(), error);
}

// Reads a CSV log back; false with *error naming the file and line.
template <typename Entry, size_t N>
bool ReadHistoryCsv(const std::string& path, const Column (&)[N],
                    Entry (*from_row)(const double*),
                    std::vector<Entry>* entries, std::string* error) {
  entries->clear();
  std::string text;
  if (!util::ReadFile(path, &text)) {
    *error = path + ": cannot read";
    return false;
  }
  std::istringstream in(text);
  std::string line, why;
  std::vector<std::string> fields;
  int number = 0;
  while (std::getline(in, line)) {
    if (++number == 1 || line.empty()) continue;  // header
    const std::string where = path + ": line " + std::to_string(number) + ": ";
    if (!util::SplitCsvRecord(line, &fields, &why)) {
      *error = where + why;
      return false;
    }
    std::vector<double> row;
    for (const std::string& field : fields) {
      char* end = nullptr;
      row.push_back(std::strtod(field.c_str(), &end));
      if (end == field.c_str() || *end != '\0') {
        *error = where + "'" + field + "' is not a number";
        return false;
      }
    }
    if (row.size() != N) {
      *error = where + std::to_string(row.size()) + " fields, expected " +
               std::to_string(N);
      return false;
    }
    entries->push_back(from_row(row.data()));
  }
  return true;
}

// Names the first setting that differs between two fingerprints.
std::string FingerprintDifference(const std::string& stored,
                                  const nlohmann::json& now) {
  nlohmann::json old;
  try {
    old = nlohmann::json::parse(stored);
  } catch (const std::exception&) {
    return "unreadable settings";
  }
  const std::string difference = util::FirstDifference(old, now);
  // Two architectures' JSON would fill the line.
  if (difference.rfind("architecture = ", 0) == 0) return "the architecture";
  return difference;
}

}  // namespace

void SaveCheckpoint(const std::string& path, const std::string& fingerprint,
                    network::Network& net, network::Optimizer& optimizer,
                    const PretrainState& state) {
  const std::string tmp = util::TemporaryPathFor(path);
  {
    util::HdfFile file(tmp, util::HdfFile::Mode::kCreate);
    file.SetAttribute("/", "format", std::string(kCheckpointFormat));
    file.SetAttribute("/", "version", kCheckpointVersion);
    file.SetAttribute("/", "fingerprint", fingerprint);
    file.SetAttribute("/", "step", state.step);
    file.SetAttribute("/", "epoch_loss_sum", state.epoch.loss_sum);
    file.SetAttribute("/", "epoch_steps", state.epoch.steps);
    file.SetAttribute("/", "epoch_correct", state.epoch.correct);
    file.SetAttribute("/", "epoch_images", state.epoch.images);
    file.SetAttribute("/", "window_loss_sum", state.window.loss_sum);
    file.SetAttribute("/", "window_steps", state.window.steps);
    file.SetAttribute("/", "window_correct", state.window.correct);
    file.SetAttribute("/", "window_images", state.window.images);
    file.SetAttribute("/", "epoch_seconds", state.epoch_seconds);
    file.SetAttribute("/", "epoch_render_seconds", state.epoch_render_seconds);
    file.SetAttribute("/", "total_seconds", state.total_seconds);
    network::SaveNetwork(file, "/network", net);
    std::string error;
    if (!network::SaveOptimizerState(file, "/optimizer", optimizer, &error))
      throw std::runtime_error(error);
    WriteHistory(state.epochs, kEpochColumns, EpochRow, "/history/epochs",
                 &file);
    WriteHistory(state.step_log, kStepColumns, StepRow, "/history/steps",
                 &file);
  }
  std::string error;
  if (!util::CommitTemporary(tmp, path, &error))
    throw std::runtime_error(error);
}

bool LoadCheckpoint(const std::string& path, const nlohmann::json& fingerprint,
                    network::Network* net, network::Optimizer* optimizer,
                    PretrainState* state, std::string* error) {
  try {
    util::HdfFile file(path, util::HdfFile::Mode::kRead);
    if (!file.HasAttribute("/", "format") ||
        file.GetStringAttribute("/", "format") != kCheckpointFormat) {
      *error = path + ": not a pretrain checkpoint (attribute format is not '" +
               kCheckpointFormat + "')";
      return false;
    }
    if (file.GetIntAttribute("/", "version") != kCheckpointVersion) {
      *error = path + ": checkpoint version " +
               std::to_string(file.GetIntAttribute("/", "version")) +
               ", expected " + std::to_string(kCheckpointVersion);
      return false;
    }
    const std::string diff = FingerprintDifference(
        file.GetStringAttribute("/", "fingerprint"), fingerprint);
    if (!diff.empty()) {
      *error = path + ": checkpoint was written with other settings (" + diff +
               "); rerun with the same flags, or delete it to start afresh";
      return false;
    }
    if (!network::LoadNetworkWeights(file, "/network", net, error)) {
      *error = path + ": " + *error;
      return false;
    }
    if (!network::LoadOptimizerState(file, "/optimizer", optimizer, error))
      return false;
    state->step = file.GetIntAttribute("/", "step");
    state->epoch.loss_sum = file.GetDoubleAttribute("/", "epoch_loss_sum");
    state->epoch.steps = file.GetIntAttribute("/", "epoch_steps");
    state->epoch.correct = file.GetIntAttribute("/", "epoch_correct");
    state->epoch.images = file.GetIntAttribute("/", "epoch_images");
    state->window.loss_sum = file.GetDoubleAttribute("/", "window_loss_sum");
    state->window.steps = file.GetIntAttribute("/", "window_steps");
    state->window.correct = file.GetIntAttribute("/", "window_correct");
    state->window.images = file.GetIntAttribute("/", "window_images");
    state->epoch_seconds = file.GetDoubleAttribute("/", "epoch_seconds");
    state->epoch_render_seconds =
        file.GetDoubleAttribute("/", "epoch_render_seconds");
    state->total_seconds = file.GetDoubleAttribute("/", "total_seconds");
    if (!ReadHistory(file, path, "/history/epochs", kEpochColumns, EpochFromRow,
                     &state->epochs, error) ||
        !ReadHistory(file, path, "/history/steps", kStepColumns, StepFromRow,
                     &state->step_log, error)) {
      return false;
    }
  } catch (const util::HdfError& e) {
    *error = e.what();
    return false;
  }
  return true;
}

bool WritePretrainCsvs(const PretrainOptions& o, const PretrainState& state,
                       std::string* error) {
  return WriteHistoryCsv(state.epochs, kEpochColumns, EpochRow, o.log_csv,
                         error) &&
         WriteHistoryCsv(state.step_log, kStepColumns, StepRow, o.steps_csv,
                         error);
}

bool ReadPretrainLogs(const std::string& log_csv, const std::string& steps_csv,
                      std::vector<PretrainEpochStats>* epochs,
                      std::vector<PretrainStepLog>* steps, std::string* error) {
  steps->clear();
  return ReadHistoryCsv(log_csv, kEpochColumns, EpochFromRow, epochs, error) &&
         ReadHistoryCsv(steps_csv, kStepColumns, StepFromRow, steps, error);
}

}  // namespace posereg::train
