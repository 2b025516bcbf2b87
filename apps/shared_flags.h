// Flags shared by several commands (see POSEREG_SHARED_FLAGS in command.h).
#ifndef POSEREG_APPS_SHARED_FLAGS_H_
#define POSEREG_APPS_SHARED_FLAGS_H_

#include <gflags/gflags.h>

DECLARE_string(out);
DECLARE_string(model);
DECLARE_string(cache);
DECLARE_string(val_cache);
DECLARE_string(heads);
// Defined in stats_command.cc (its first flag; see tests/apps/cli_test.cc),
// accepted by cache and finetune too.
DECLARE_string(dataset);
DECLARE_string(split);
DECLARE_string(filter);
DECLARE_string(classes);
DECLARE_double(context_padding);
DECLARE_string(layer);
DECLARE_uint64(seed);

#include <string>

namespace posereg::apps {

// The crop's context padding for `model_path`: --context_padding when given
// on the command line, else the model's recorded
// /preprocessing context_padding (the crop it was trained on, e.g. 0.1 for
// posereg pretrain's models), else 0. A model file that cannot be read gives
// 0 here; the command's own model loading reports that error.
double ContextPaddingFor(const std::string& model_path);

// The model file's recorded /preprocessing context_padding into *padding;
// false (and *padding unchanged) when the file cannot be read or records
// none.
bool RecordedContextPadding(const std::string& model_path, double* padding);

}  // namespace posereg::apps

#endif  // POSEREG_APPS_SHARED_FLAGS_H_
