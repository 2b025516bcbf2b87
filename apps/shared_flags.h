// Flags that several commands take, each described once here: a command's
// AddFlags binds one to its own field with AddSharedFlag(flags, "out",
// &out), and the field's initial value is its default.
#ifndef POSEREG_APPS_SHARED_FLAGS_H_
#define POSEREG_APPS_SHARED_FLAGS_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "apps/flags.h"

namespace posereg::apps {

// name: out, model, cache, val_cache, heads, dataset, split, filter,
// backgrounds, layer (strings), seed (uint64), float16 (bool), classes
// (class ids); any other name is a programming error.
void AddSharedFlag(FlagTable* flags, const std::string& name,
                   std::string* field);
// --classes: comma-separated PASCAL3D+ class names into their ids
// (data::Pascal3dClasses order), 'all' or empty for none (the 12 classes);
// an unknown name is refused with the list of valid ones.
void AddSharedFlag(FlagTable* flags, const std::string& name,
                   std::vector<int>* class_ids);
void AddSharedFlag(FlagTable* flags, const std::string& name, uint64_t* field);
void AddSharedFlag(FlagTable* flags, const std::string& name, bool* field);
// --tta=none|flip (test-time augmentation): *flip is true for flip, the
// fusion of a prediction with its mirror image's (src/train/flip_tta.h).
// `help` says what the command does with it.
void AddTtaFlag(FlagTable* flags, bool* flip, const std::string& help);
// --context_padding: unset unless given (ContextPaddingFor).
void AddContextPaddingFlag(FlagTable* flags, std::optional<double>* field);

// The crop's context padding for `model_path`: `given` when set (the
// command line's --context_padding), else the model's recorded
// /preprocessing context_padding (the crop it was trained on, e.g. 0.1 for
// posereg pretrain's models), else 0. A model file that cannot be read gives
// 0 here; the command's own model loading reports that error.
double ContextPaddingFor(const std::optional<double>& given,
                         const std::string& model_path);

// The model file's recorded /preprocessing context_padding into *padding;
// false (and *padding unchanged) when the file cannot be read or records
// none.
bool RecordedContextPadding(const std::string& model_path, double* padding);

}  // namespace posereg::apps

#endif  // POSEREG_APPS_SHARED_FLAGS_H_
