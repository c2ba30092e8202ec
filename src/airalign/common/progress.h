// Progress of long work: a bar with rate and ETA on a terminal, periodic log lines otherwise (logs, Slurm).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

namespace airalign {

// An observer of the bars of one thread's jobs (the Python module's callback and Ctrl-C check): a bar made on a
// thread while a hook is installed there calls it on each advance() and finish(), on the thread that advances the
// bar (the job's own thread, or a worker's under the job's lock: one call at a time), with the label, the units
// done, the total and the unit name. It may throw to stop the job: the exception leaves advance() and unwinds the
// job like any other error (outputs are written atomically, so a rerun resumes).
// With `quiet` the bar and the log lines are not printed (the observer shows progress its own way).
struct ProgressEvent {
  const std::string& label;
  int64_t done, total;
  const std::string& unit;
  bool final;
};
using ProgressHook = std::function<void(const ProgressEvent&)>;
// Installs `hook` (empty: none) for the bars made on the calling thread from now on, and returns the one it
// replaces. Other threads' hooks and the bars already made keep theirs: two jobs started from two threads (two
// Python threads, each with its callback) each report to their own, and one ending does not touch the other's.
ProgressHook set_progress_hook(ProgressHook hook, bool quiet);

class Progress {
 public:
  // `unit` names what is counted ("pairs", "epochs"); `done` is work finished before this run (resume).
  Progress(std::string label, int64_t total, std::string unit, int64_t done = 0);
  ~Progress();
  void advance(int64_t n = 1);
  // Work found already done part-way through (a resumed part of a larger job): counted as done, not in the rate.
  void skip(int64_t n) {
    done_ += n;
    start_done_ += n;
  }
  void set_note(std::string note) { note_ = std::move(note); }
  void set_label(std::string label) { label_ = std::move(label); }
  void finish();
  double rate() const;  // units per second over this run

  struct Hook {
    ProgressHook fn;
    bool quiet;
  };

 private:
  void print(bool final);
  std::string label_, unit_, note_;
  int64_t total_, done_, start_done_;
  std::shared_ptr<const Hook> hook_;  // the constructing thread's hook then (set_progress_hook), or none
  bool quiet_;
  bool tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_print_;
};

std::string format_duration(double seconds);

}  // namespace airalign
