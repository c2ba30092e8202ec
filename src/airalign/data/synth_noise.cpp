#include "airalign/data/synth_noise.h"

namespace airalign::data::synth_detail {

uint64_t splitmix(uint64_t& s) {
  uint64_t z = (s += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

uint64_t hash_u64(uint64_t x) {
  uint64_t s = x;
  return splitmix(s);
}

uint64_t scene_seed(uint64_t seed, const std::string& split, int index) {
  uint64_t h = 0xcbf29ce484222325ull;  // FNV-1a over the split name, then mixed with the run seed and the index
  for (unsigned char c : split) h = (h ^ c) * 0x100000001b3ull;
  return hash_u64(hash_u64(seed) ^ h ^ hash_u64(static_cast<uint64_t>(index) + 0x51ed2701ull));
}

}  // namespace airalign::data::synth_detail
