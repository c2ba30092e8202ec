// The body of airalign's fused attention kernel for one instruction set, included by attention_cpu.cpp once per
// set inside a namespace of its own, after it has defined AIRALIGN_TARGET (the function attribute that enables the
// set) and `struct Isa` (its vector type V of kLanes floats and the operations below). A register tile is kMR rows
// × kNR = 2 vectors of columns; key panels are [64][kNR] (a key per column), value panels [Tpad][kNR].

constexpr int64_t kNR = 2 * Isa::kLanes;

// exp(x) for x <= 0 (Cephes' single-precision polynomial, about 1 ulp); below -87.3 the result is about 1e-38.
AIRALIGN_TARGET inline Isa::V exp_nonpositive(Isa::V x) {
  x = Isa::max(x, Isa::set1(-87.3f));
  const Isa::V n = Isa::round(Isa::mul(x, Isa::set1(1.44269504088896341f)));
  Isa::V r = Isa::fnmadd(n, Isa::set1(0.693359375f), x);
  r = Isa::fnmadd(n, Isa::set1(-2.12194440e-4f), r);
  Isa::V p = Isa::set1(1.9875691500e-4f);
  p = Isa::fmadd(p, r, Isa::set1(1.3981999507e-3f));
  p = Isa::fmadd(p, r, Isa::set1(8.3334519073e-3f));
  p = Isa::fmadd(p, r, Isa::set1(4.1665795894e-2f));
  p = Isa::fmadd(p, r, Isa::set1(1.6666665459e-1f));
  p = Isa::fmadd(p, r, Isa::set1(5.0000001201e-1f));
  p = Isa::fmadd(p, Isa::mul(r, r), Isa::add(r, Isa::set1(1.0f)));
  return Isa::mul(p, Isa::pow2(n));
}

// s[r][0..kNR) = q_r · (the panel's kNR keys), for MR query rows.
template <int MR>
AIRALIGN_TARGET void score_tile(const float* q, int64_t q_stride, const float* panel, float* s, int64_t s_stride) {
  Isa::V acc[MR][2];
  for (int r = 0; r < MR; ++r) acc[r][0] = acc[r][1] = Isa::zero();
  for (int64_t d = 0; d < kD; ++d) {
    const Isa::V b0 = Isa::load(panel + d * kNR), b1 = Isa::load(panel + d * kNR + Isa::kLanes);
    for (int r = 0; r < MR; ++r) {
      const Isa::V a = Isa::set1(q[r * q_stride + d]);
      acc[r][0] = Isa::fmadd(a, b0, acc[r][0]);
      acc[r][1] = Isa::fmadd(a, b1, acc[r][1]);
    }
  }
  for (int r = 0; r < MR; ++r) {
    Isa::storeu(s + r * s_stride, acc[r][0]);
    Isa::storeu(s + r * s_stride + Isa::kLanes, acc[r][1]);
  }
}

// o[r][0..kNR) = inv[r] · Σ_t p[r][t] · panel[t][0..kNR), for MR rows of weights over Tpad keys.
template <int MR>
AIRALIGN_TARGET void value_tile(const float* p, int64_t p_stride, const float* panel, int64_t Tpad, const float* inv,
                                float* o, int64_t o_stride) {
  Isa::V acc[MR][2];
  for (int r = 0; r < MR; ++r) acc[r][0] = acc[r][1] = Isa::zero();
  for (int64_t t = 0; t < Tpad; ++t) {
    const Isa::V b0 = Isa::load(panel + t * kNR), b1 = Isa::load(panel + t * kNR + Isa::kLanes);
    for (int r = 0; r < MR; ++r) {
      const Isa::V a = Isa::set1(p[r * p_stride + t]);
      acc[r][0] = Isa::fmadd(a, b0, acc[r][0]);
      acc[r][1] = Isa::fmadd(a, b1, acc[r][1]);
    }
  }
  for (int r = 0; r < MR; ++r) {
    const Isa::V w = Isa::set1(inv[r]);
    Isa::storeu(o + r * o_stride, Isa::mul(acc[r][0], w));
    Isa::storeu(o + r * o_stride + Isa::kLanes, Isa::mul(acc[r][1], w));
  }
}

// The tile for the rows left (MR, or fewer at the end of a block).
template <int MR>
AIRALIGN_TARGET void score_tiles(int64_t rows_left, const float* q, int64_t q_stride, const float* panel, float* s,
                                 int64_t s_stride) {
  if constexpr (MR > 1) {
    if (rows_left < MR) return score_tiles<MR - 1>(rows_left, q, q_stride, panel, s, s_stride);
  }
  score_tile<MR>(q, q_stride, panel, s, s_stride);
}
template <int MR>
AIRALIGN_TARGET void value_tiles(int64_t rows_left, const float* p, int64_t p_stride, const float* panel, int64_t Tpad,
                                 const float* inv, float* o, int64_t o_stride) {
  if constexpr (MR > 1) {
    if (rows_left < MR) return value_tiles<MR - 1>(rows_left, p, p_stride, panel, Tpad, inv, o, o_stride);
  }
  value_tile<MR>(p, p_stride, panel, Tpad, inv, o, o_stride);
}

// One row of scores s[0..T) becomes exp((s - max) · scale), s[T..Tpad) zero; returns 1 / their sum.
AIRALIGN_TARGET float softmax_row(float* s, int64_t T, int64_t Tpad, float scale) {
  Isa::V mv = Isa::set1(-INFINITY);
  int64_t t = 0;
  for (; t + Isa::kLanes <= T; t += Isa::kLanes) mv = Isa::max(mv, Isa::loadu(s + t));
  alignas(64) float lanes[Isa::kLanes];
  Isa::store(lanes, mv);
  float m = *std::max_element(lanes, lanes + Isa::kLanes);
  for (; t < T; ++t) m = std::max(m, s[t]);
  const Isa::V sc = Isa::set1(scale), ms = Isa::set1(m * scale);
  Isa::V sum = Isa::zero();
  for (t = 0; t + Isa::kLanes <= T; t += Isa::kLanes) {
    const Isa::V e = exp_nonpositive(Isa::fmsub(Isa::loadu(s + t), sc, ms));
    Isa::storeu(s + t, e);
    sum = Isa::add(sum, e);
  }
  Isa::store(lanes, sum);
  double total = 0.0;
  for (float x : lanes) total += x;
  for (; t < T; ++t) {
    alignas(64) float one[Isa::kLanes] = {s[t] * scale - m * scale};
    Isa::store(one, exp_nonpositive(Isa::load(one)));
    s[t] = one[0];
    total += one[0];
  }
  std::fill(s + T, s + Tpad, 0.0f);
  return static_cast<float>(1.0 / total);
}

// One task: query rows [i0, i0 + n) (n <= kRowBlock) of one sequence and head, whose first row is q0 (rows q_t
// floats apart), against packed keys kp and values vp; out points at row i0 (rows out_t floats apart). scores holds
// kRowBlock × Tpad floats.
AIRALIGN_TARGET void attend_rows(const float* q0, int64_t q_t, int64_t n, int64_t T, const float* kp, const float* vp,
                                 float scale, float* scores, float* out, int64_t out_t) {
  const int64_t Tpad = round_up(T, kNR);
  for (int64_t t0 = 0; t0 < Tpad; t0 += kNR)
    for (int64_t r = 0; r < n; r += kMR)
      score_tiles<kMR>(n - r, q0 + r * q_t, q_t, kp + t0 * kD, scores + r * Tpad + t0, Tpad);
  float inv[kRowBlock];
  for (int64_t r = 0; r < n; ++r) inv[r] = softmax_row(scores + r * Tpad, T, Tpad, scale);
  for (int64_t j = 0; j < kD; j += kNR)
    for (int64_t r = 0; r < n; r += kMR)
      value_tiles<kMR>(n - r, scores + r * Tpad, Tpad, vp + j * Tpad, Tpad, inv + r, out + r * out_t + j, out_t);
}
