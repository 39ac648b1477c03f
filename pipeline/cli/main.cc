// sparsenvs: novel views from 2-3 photos. Dispatches to the subcommand table.
#include <malloc.h>
#include <torch/torch.h>

#include <cstring>
#include <iostream>
#include <new>
#include <thread>

#include "model/blas.h"
#include "pipeline/cli/commands.h"

namespace {

// Large temporaries are slow here: the kernel spends up to ~45 % of a render handing out fresh
// pages when glibc returns freed memory (docs/design.md §6). Keep freed memory in the process instead:
// no mmap'ed chunks, and no trimming at all (-1). The earlier trim threshold of 1 GiB still let a
// fine-tune at feature scale 2 (peaks near 6 GB) give memory back and fault it in again at every
// step, half of its time in the kernel.
void KeepFreedMemory() {
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, -1);
  mallopt(M_TOP_PAD, 256 << 20);
}

}  // namespace

int main(int argc, char** argv) {
  KeepFreedMemory();
  // LibTorch defaults to one thread here; use every core unless the user set OMP_NUM_THREADS.
  if (std::getenv("OMP_NUM_THREADS") == nullptr)
    at::set_num_threads(static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  // One OpenBLAS thread unless the user set OPENBLAS_NUM_THREADS (model/blas.h says why): 20
  // fine-tune steps took 26-28 s instead of 45 s, a render 0.68 of the time.
  if (std::getenv("OPENBLAS_NUM_THREADS") == nullptr) sparsenvs::SetBlasThreads(1);

  const auto& commands = sparsenvs::Commands();
  if (argc >= 2 && (!std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h"))) return commands.front().run({});
  if (argc < 2) {  // no command: the list, and the exit status of a usage error
    commands.front().run({});
    return 2;
  }
  if (!std::strcmp(argv[1], "--version")) argv[1] = const_cast<char*>("version");
  const std::vector<std::string> args(argv + 2, argv + argc);
  for (const auto& command : commands) {
    if (command.name != std::string(argv[1])) continue;
    // The commands turn bad input into the project's Error and report it themselves; whatever
    // still escapes (another library's exception, memory running out) is one line and exit 1,
    // never an abort.
    try {
      return command.run(args);
    } catch (const std::bad_alloc&) {
      std::cerr << "sparsenvs " << argv[1] << ": error: out of memory\n";
    } catch (const std::exception& e) {
      std::cerr << "sparsenvs " << argv[1] << ": error: " << e.what() << " (an unexpected error; please report it)\n";
    } catch (...) {
      std::cerr << "sparsenvs " << argv[1] << ": error: an unexpected error (please report it)\n";
    }
    return 1;
  }
  std::cerr << "sparsenvs: unknown command '" << argv[1] << "' (run `sparsenvs help` for the list)\n";
  return 2;
}
