// Progress of long work: a bar with rate and ETA on a terminal, periodic log lines otherwise (logs, Slurm).
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace airalign {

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

 private:
  void print(bool final);
  std::string label_, unit_, note_;
  int64_t total_, done_, start_done_;
  bool tty_, finished_ = false;
  std::chrono::steady_clock::time_point start_, last_print_;
};

std::string format_duration(double seconds);

}  // namespace airalign
