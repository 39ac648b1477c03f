#pragma once
// `sparsenvs bench`: speed against error. Every configuration runs the evaluation protocol's first
// N test views in one process, timed side by side with the baseline, and the table reports ratios.
#include <string>
#include <utility>
#include <vector>

#include "pipeline/eval/protocol.h"

namespace sparsenvs {

struct BenchOptions {
  std::string scene;
  std::string protocol;  // "llff" or "blender"; empty: llff when the folder has poses_bounds.npy
  std::string checkpoint = kDefaultCheckpoint;
  std::string out;       // default: bench/<scene folder name>
  int views = 1;         // test views per configuration
  // "key=v1,v2,...": each value is one configuration, the baseline with only that key changed.
  std::vector<std::string> sweeps;
  // "key=v;key=v": one configuration with several keys changed.
  std::vector<std::string> configs;
  void Check() const;    // throws sparsenvs::Error
};

// CPU time the hypervisor gave to other machines ("steal", proc(5)) as a share of all CPU time
// between two readings of /proc/stat's "cpu" line; on a shared virtual machine it slows every
// configuration measured while it lasts, so bench.csv reports it per configuration.
struct CpuTimes {
  double total = 0;  // user + nice + system + idle + iowait + irq + softirq + steal (guest time is within user)
  double steal = 0;
};
CpuTimes ParseCpuLine(const std::string& line);  // "cpu  u n s i w q sq st g gn"; zeros when malformed
CpuTimes ReadCpuTimes();                         // from /proc/stat; zeros where unreadable
double StealShare(const CpuTimes& before, const CpuTimes& after);  // -1 when unknown

// Whether configuration i of (seconds per view, PSNR) points is dominated: another is no slower and
// no worse, and faster or better. PSNRs within 1e-3 dB count as equal (a render that differs only
// by float rounding is no better), so of two such configurations the slower one is dominated.
bool ParetoDominated(const std::vector<std::pair<double, double>>& seconds_psnr, size_t i);

// The keys a --sweep or --config may set, one per line with its range and meaning (for --help).
std::string BenchKeysHelp();

// Writes bench.csv, bench.png (PSNR against seconds per view, Pareto front) and profile.csv
// (seconds per network part for each configuration). Returns the output folder.
std::string Bench(const BenchOptions& options);

}  // namespace sparsenvs
