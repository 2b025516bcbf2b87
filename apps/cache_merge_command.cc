// posereg cache-merge: joins the shards of a sharded `posereg cache` run
// (--shard_index/--num_shards) into one cache, in shard order.
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "apps/shared_flags.h"
#include "src/features/cache_builder.h"
#include "src/util/atomic_file.h"

namespace posereg::apps {
namespace {

struct CacheMergeCommandOptions {
  std::string out;
  std::string shards;

  void AddFlags(FlagTable* flags);
  // Empty when the options can run, else one line naming the flag; the
  // shard files, also positional, are checked with them in RunCacheMerge.
  std::string Check() const;
  nlohmann::json ToJson() const { return FlagsToJson(*this); }
};

std::string CacheMergeCommandOptions::Check() const {
  if (out.empty()) return "--out is required";
  return "";
}

void CacheMergeCommandOptions::AddFlags(FlagTable* flags) {
  AddSharedFlag(flags, "out", &out);
  flags->Add("shards", &shards,
             "Comma-separated shard files (besides, or instead of, the "
             "positional SHARD arguments)");
}

int RunCacheMerge(int argc, char** argv) {
  CacheMergeCommandOptions cmd;
  FlagTable flags;
  cmd.AddFlags(&flags);
  // The shard files may also be given as positional arguments.
  std::vector<std::string> shards;
  ParseCommandFlags("cache-merge", &flags, argc, argv, &shards);
  {
    std::stringstream list(cmd.shards);
    for (std::string item; std::getline(list, item, ',');) {
      if (!item.empty()) shards.push_back(item);
    }
  }
  for (const std::string& shard : shards) {
    if (!util::FileExists(shard)) {
      std::cerr << "posereg cache-merge: unexpected argument '" << shard
                << "' (not an existing shard file; usage: posereg cache-merge "
                   "--out=ALL.h5 "
                   "SHARD0.h5 SHARD1.h5 ...)"
                << std::endl;
      return 2;
    }
  }
  if (const std::string error = cmd.Check(); !error.empty())
    return Fail("cache-merge: " + error);
  if (shards.empty())
    return Fail(
        "cache-merge: no shard files given (posereg cache-merge --out=ALL.h5 "
        "SHARD...)");
  features::MergeReport report;
  std::string error;
  if (!features::MergeFeatureCaches(shards, cmd.out, &report, &error))
    return Fail(error);
  std::printf(
      "{\"out\": \"%s\", \"rows\": %lld, \"shards\": %d, \"seconds\": %.3f}\n",
      cmd.out.c_str(), static_cast<long long>(report.rows), report.num_shards,
      report.seconds);
  return 0;
}

}  // namespace

POSEREG_COMMAND(
    31, "cache-merge", "Join the shards of a sharded posereg cache run",
    "Usage: posereg cache-merge --out=ALL.h5 SHARD0.h5 SHARD1.h5 ...\n"
    "   or: posereg cache-merge --out=ALL.h5 "
    "--shards=SHARD0.h5,SHARD1.h5,...\n\n"
    "The shards must be exactly shards 0..k-1 of one run (same model, layer, "
    "augmentation, split, filter, classes); they are joined in shard order, so "
    "the result has the rows of the unsharded run in the same order.",
    RunCacheMerge);

}  // namespace posereg::apps
