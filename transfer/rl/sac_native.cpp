// One SAC update on a CPU: the gradients of SAC.compute_gradients, then Adam and the target step.
//
// At (64, 64) networks and batch 256 an update is about 20 small matrix products; with torch
// ops around them, framework overhead costs more than the products (bench/sac.py). Here the
// products are register-tiled loops written for these shapes (a BLAS's general sgemm is slower
// on them, much slower on CPUs it does not tune for), and everything between them is a plain
// loop that the compiler vectorizes. Built and loaded by transfer/rl/native.py;
// tests/test_sac.py checks updates of it against the torch ops.
//
// Layout (as transfer/sac.py): params = [actors (n rows) | critics (2n rows: critic 1 of each
// learner, then critic 2) | log_alpha (n)], each network row its layers' (weight (in, out)
// row-major, bias (out)) in order. The critics' first layer takes (s, a): observation rows first.
// All arrays are contiguous float32; every row-major matrix has the row stride given beside it.

#include <xmmintrin.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

namespace {

// The matrix products, written for these shapes (a few hundred rows, 1-192 columns, 1-256 inner)
// rather than called from a BLAS: a tile of MR rows x NV vectors of C stays in registers while
// the inner dimension streams past, each step one broadcast of A and NV loads of B's row. The
// vector width is the widest this CPU has (-march=native): 16 floats with AVX-512, else 8.
#if defined(__AVX512F__)
constexpr int W = 16;
#else
constexpr int W = 8;
#endif
constexpr int MR = 6;  // 6 x 2 accumulators + 2 of B + 1 broadcast fit 16 registers of AVX2
typedef float vec __attribute__((vector_size(W * 4)));
typedef float vec_u __attribute__((vector_size(W * 4), aligned(4), may_alias));

inline vec load(const float* p) { return *reinterpret_cast<const vec_u*>(p); }
inline void store(float* p, vec v) { *reinterpret_cast<vec_u*>(p) = v; }

// C[MR' x NV W] (+)= A[MR' x K] B[K x NV W], A's element (i, k) at A[i rs + k cs], B row-major.
template <int R, int NV>
inline void tile(int K, const float* A, std::ptrdiff_t rs, std::ptrdiff_t cs, const float* B, std::ptrdiff_t ldb,
                 float* C, std::ptrdiff_t ldc, bool add) {
  vec acc[R][NV];
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) acc[r][v] = vec{};
  for (int k = 0; k < K; ++k) {
    const float* b = B + k * ldb;
    vec bv[NV];
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) bv[v] = load(b + v * W);
    const float* a = A + k * cs;
#pragma GCC unroll 8
    for (int r = 0; r < R; ++r) {
      const float ar = a[r * rs];
#pragma GCC unroll 4
      for (int v = 0; v < NV; ++v) acc[r][v] += ar * bv[v];
    }
  }
#pragma GCC unroll 8
  for (int r = 0; r < R; ++r)
#pragma GCC unroll 4
    for (int v = 0; v < NV; ++v) {
      float* c = C + r * ldc + v * W;
      store(c, add ? load(c) + acc[r][v] : acc[r][v]);
    }
}

// Every row of a panel of NV W columns: whole tiles of MR rows, then one of the rest.
template <int NV>
void panel(int M, int K, const float* A, std::ptrdiff_t rs, std::ptrdiff_t cs, const float* B,
           std::ptrdiff_t ldb, float* C, std::ptrdiff_t ldc, bool add) {
  int i = 0;
  for (; i + MR <= M; i += MR) tile<MR, NV>(K, A + i * rs, rs, cs, B, ldb, C + i * ldc, ldc, add);
  const float* a = A + i * rs;
  float* c = C + i * ldc;
  switch (M - i) {
    case 5: tile<5, NV>(K, a, rs, cs, B, ldb, c, ldc, add); break;
    case 4: tile<4, NV>(K, a, rs, cs, B, ldb, c, ldc, add); break;
    case 3: tile<3, NV>(K, a, rs, cs, B, ldb, c, ldc, add); break;
    case 2: tile<2, NV>(K, a, rs, cs, B, ldb, c, ldc, add); break;
    case 1: tile<1, NV>(K, a, rs, cs, B, ldb, c, ldc, add); break;
    default: break;
  }
}

// C (+)= A B with B row-major (K x N): panels of 2 W and W columns, the last N % W one by one.
void broadcast_product(int M, int N, int K, const float* A, std::ptrdiff_t rs, std::ptrdiff_t cs,
                       const float* B, std::ptrdiff_t ldb, float* C, std::ptrdiff_t ldc, bool add) {
  int j = 0;
  for (; j + 2 * W <= N; j += 2 * W) panel<2>(M, K, A, rs, cs, B + j, ldb, C + j, ldc, add);
  if (j + W <= N) panel<1>(M, K, A, rs, cs, B + j, ldb, C + j, ldc, add), j += W;
  for (; j < N; ++j)
    for (int i = 0; i < M; ++i) {
      float total = 0.f;
      for (int k = 0; k < K; ++k) total += A[i * rs + k * cs] * B[k * ldb + j];
      C[i * ldc + j] = add ? C[i * ldc + j] + total : total;
    }
}

// C (+)= A B^T for few columns (N < W): rows of A (M x K) against rows of B (N x K), both
// contiguous along k, NC columns at a time.
void dot_product(int M, int N, int K, const float* A, int lda, const float* B, int ldb, float* C,
                 int ldc, bool add) {
  constexpr int NC = 8;
  const int kv = K - K % W;
  for (int i = 0; i < M; ++i) {
    const float* a = A + size_t(i) * lda;
    for (int j0 = 0; j0 < N; j0 += NC) {
      const int nc = std::min(NC, N - j0);
      vec acc[NC] = {};
      for (int k = 0; k < kv; k += W) {
        const vec av = load(a + k);
        for (int j = 0; j < nc; ++j) acc[j] += av * load(B + size_t(j0 + j) * ldb + k);
      }
      for (int j = 0; j < nc; ++j) {
        float total = 0.f;
        for (int l = 0; l < W; ++l) total += acc[j][l];
        for (int k = kv; k < K; ++k) total += a[k] * B[size_t(j0 + j) * ldb + k];
        float& c = C[size_t(i) * ldc + j0 + j];
        c = add ? c + total : total;
      }
    }
  }
}

// Row-major C (M x N) = op(A) op(B), plus C when beta is 1 (beta is 0 or 1).
void gemm(bool ta, bool tb, int M, int N, int K, const float* A, int lda, const float* B, int ldb,
          float* C, int ldc, float beta = 0.f) {
  const bool add = beta != 0.f;
  if (!ta && (tb || N == 1) && N < W) {  // few columns, each a row of B^T
    dot_product(M, N, K, A, lda, B, tb ? ldb : 1, C, ldc, add);
    return;
  }
  if (ta && !tb && N == 1 && ldc == 1) {  // a column C = A^T b, as the row C^T = b^T A
    broadcast_product(1, M, K, B, 0, ldb, A, lda, C, M, add);
    return;
  }
  thread_local std::vector<float> packed;
  if (tb) {  // B^T, row-major K x N
    packed.resize(size_t(K) * N);
    for (int j = 0; j < N; ++j)
      for (int k = 0; k < K; ++k) packed[size_t(k) * N + j] = B[size_t(j) * ldb + k];
    B = packed.data(), ldb = N;
  }
  broadcast_product(M, N, K, A, ta ? 1 : lda, ta ? lda : 1, B, ldb, C, ldc, add);
}

// exp, log and tanh on whole vectors (Cephes' single-precision polynomials, within a few ulp):
// libm's scalar calls cost more than all the products of an update's two policy samples.
typedef int vint __attribute__((vector_size(W * 4)));

inline vec splat(float x) { return vec{} + x; }

inline vec vexp(vec x) {
  x = x < splat(88.3f) ? x : splat(88.3f);
  x = x > splat(-87.3f) ? x : splat(-87.3f);
  const vec fx = x * 1.44269504088896341f + 0.5f;
  vec n = __builtin_convertvector(__builtin_convertvector(fx, vint), vec);
  n -= n > fx ? splat(1.f) : splat(0.f);  // floor
  const vec r = x - n * 0.693359375f + n * 2.12194440e-4f;
  vec p = splat(1.9875691500e-4f);
  for (float c : {1.3981999507e-3f, 8.3334519073e-3f, 4.1665795894e-2f, 1.6666665459e-1f,
                  5.0000001201e-1f})
    p = p * r + c;
  p = p * r * r + r + 1.f;
  const vint bits = (__builtin_convertvector(n, vint) + 127) << 23;
  vec scale;
  __builtin_memcpy(&scale, &bits, sizeof scale);
  return p * scale;
}

// log z for z in [1, 2]: z = m 2^e with m in [sqrt(1/2), sqrt(2)), then log(1 + (m - 1)).
inline vec vlog_1_2(vec z) {
  const vint big = z > splat(1.41421356237f);
  const vec e = big ? splat(1.f) : splat(0.f);
  const vec x = (big ? z * 0.5f : z) - 1.f;
  vec y = splat(7.0376836292e-2f);
  for (float c : {-1.1514610310e-1f, 1.1676998740e-1f, -1.2420140846e-1f, 1.4249322787e-1f,
                  -1.6668057665e-1f, 2.0000714765e-1f, -2.4999993993e-1f, 3.3333331174e-1f})
    y = y * x + c;
  const vec x2 = x * x;
  y = y * x * x2 - e * 2.12194440e-4f - 0.5f * x2;
  return x + y + e * 0.693359375f;
}

inline vec vabs(vec x) { return x < splat(0.f) ? -x : x; }

inline vec vtanh(vec x) {
  const vec ax = vabs(x), z = x * x;
  vec small = splat(-5.70498872745e-3f);
  for (float c : {2.06390887954e-2f, -5.37397155531e-2f, 1.33314422036e-1f, -3.33332819422e-1f})
    small = small * z + c;
  small = small * z * x + x;
  const vec big = 1.f - 2.f / (vexp(2.f * ax) + 1.f);
  return ax < splat(0.625f) ? small : (x < splat(0.f) ? -big : big);
}

// softplus(x) = max(x, 0) + log(1 + exp(-|x|)).
inline vec vsoftplus(vec x) {
  return (x > splat(0.f) ? x : splat(0.f)) + vlog_1_2(1.f + vexp(-vabs(x)));
}

// One MLP of sizes sz[0] -> ... -> sz.back(): weight and bias of each layer, as pointers into a row.
template <typename T>
struct Layers {
  std::vector<T*> w, b;
  Layers(T* row, const std::vector<int>& sz) {
    for (size_t j = 0; j + 1 < sz.size(); ++j) {
      w.push_back(row);
      row += sz[j] * sz[j + 1];
      b.push_back(row);
      row += sz[j + 1];
    }
  }
};

int numel(const std::vector<int>& sz) {
  int total = 0;
  for (size_t j = 0; j + 1 < sz.size(); ++j) total += (sz[j] + 1) * sz[j + 1];
  return total;
}

// Scratch space of one thread, reused by every update: arrays are handed out in order from
// blocks that are never moved, and a new block is added when one runs out.
struct Scratch {
  std::vector<std::vector<float>> blocks;
  size_t block = 0, used = 0;
  struct Mark {
    size_t block, used;
  };
  Mark mark() const { return {block, used}; }
  void release(Mark m) { block = m.block, used = m.used; }  // hand back everything since m
  void reset() { release({0, 0}); }
  float* take(size_t count) {
    count = (count + 15) & ~size_t(15);  // 64-byte steps keep every array aligned alike
    while (block < blocks.size() && used + count > blocks[block].size()) ++block, used = 0;
    if (block == blocks.size()) blocks.emplace_back(std::max(count, size_t(1) << 20));
    float* p = blocks[block].data() + used;
    used += count;
    return p;
  }
};

// y = x @ W + b, then ReLU unless last.
void layer(const float* x, int rows, int in, int out, const float* w, const float* b, float* y,
           bool relu) {
  gemm(false, false, rows, out, in, x, in, w, out, y, out);
  for (int r = 0; r < rows; ++r) {
    float* yr = y + size_t(r) * out;
#pragma omp simd
    for (int c = 0; c < out; ++c) yr[c] = relu ? std::max(yr[c] + b[c], 0.f) : yr[c] + b[c];
  }
}

// The layers after the first, from x[0] = ReLU(first layer) (rows x sz[1]); x[j] is the input of
// layer j + 1 (allocated here), the output goes to out (rows x sz.back()).
void hidden_forward(const Layers<const float>& net, const std::vector<int>& sz, int rows,
                    std::vector<float*>& x, float* out, Scratch& s) {
  const size_t depth = sz.size() - 1;  // layers
  for (size_t j = 1; j < depth; ++j) {
    const bool last = j + 1 == depth;
    float* y = last ? out : s.take(size_t(rows) * sz[j + 1]);
    layer(x[j - 1], rows, sz[j], sz[j + 1], net.w[j], net.b[j], y, !last);
    if (!last) x.push_back(y);
  }
}

// Backpropagate g (rows x sz.back(), dLoss/d output) through the layers after the first. Parameter
// gradients come from the first prow rows only (one pass serves a loss that trains these weights
// and one that only passes through them). Each layer's gradient overwrites its input x[j], which
// is not needed after (a smaller working set stays in cache); ``back`` holds rows x the widest
// hidden layer. Returns x[0], now dLoss/d(first layer's pre-activation) of all rows.
float* hidden_backward(const Layers<const float>& net, Layers<float>& grad,
                       const std::vector<int>& sz, const std::vector<float*>& x, int rows,
                       int prow, const float* g, float* back) {
  for (size_t j = sz.size() - 2; j >= 1; --j) {
    const int in = sz[j], out = sz[j + 1];
    float* xj = x[j - 1];
    gemm(true, false, in, out, prow, xj, in, g, out, grad.w[j], out);
    float* db = grad.b[j];
    std::fill(db, db + out, 0.f);
    for (int r = 0; r < prow; ++r) {
#pragma omp simd
      for (int c = 0; c < out; ++c) db[c] += g[size_t(r) * out + c];
    }
    gemm(false, true, rows, in, out, g, out, net.w[j], out, back, in);
    const size_t count = size_t(rows) * in;
#pragma omp simd
    for (size_t i = 0; i < count; ++i) xj[i] = xj[i] > 0.f ? back[i] : 0.f;
    g = xj;
  }
  return x[0];
}

struct Problem {
  int n, batch, obs, act, capacity;
  std::vector<int> hidden;
  std::vector<int> actor_sizes, critic_sizes;  // (obs, hidden..., 2 act) and (obs + act, hidden..., 1)
  int actor_numel, critic_numel;               // parameters of one actor, of one critic
  float gamma, target_entropy, log_std_min, log_std_max;
  const int64_t* index;                                 // (n, batch) slots of each member's ring
  const float *obs_table, *act_table, *rew_table, *next_obs_table, *term_table;  // (n, capacity, .)
  const float *rewards, *next_noise, *noise;            // rewards (n, batch) or null: the stored ones
  const float *params, *target;
  float *grad, *metrics;
};

// rows[i] = table[index[i]], for rows of w floats.
void gather(const float* table, const int64_t* index, int count, int w, float* rows) {
  for (int i = 0; i < count; ++i) std::copy_n(table + size_t(index[i]) * w, w, rows + size_t(i) * w);
}

// The tanh-Gaussian sample of transfer/policy.py for rows of actor outputs [mean | raw log-std]:
// a = tanh(mean + std * noise) and log pi(a) (summed over actions), and what the backward needs.
// The rows' means and raw log-stds are gathered into flat arrays first, so that every function
// runs on whole vectors; the last count % W entries go through one padded vector.
void squash(const float* out, const float* noise, int rows, int ad, float log_std_min,
            float log_std_max, float* action, float* logp, Scratch& s, float* std_ = nullptr,
            float* tanh_raw = nullptr) {
  const auto scope = s.mark();
  const size_t count = size_t(rows) * ad;
  float *mean = s.take(count), *raw = s.take(count), *term = s.take(count);
  for (int r = 0; r < rows; ++r) {
    std::copy_n(out + size_t(r) * 2 * ad, ad, mean + size_t(r) * ad);
    std::copy_n(out + size_t(r) * 2 * ad + ad, ad, raw + size_t(r) * ad);
  }
  const float half = 0.5f * (log_std_max - log_std_min);
  const float constant = 0.5f * std::log(2.f * float(M_PI)) + 2.f * std::log(2.f);
  auto block = [&](size_t i, size_t n) {  // entries [i, i + n), n <= W
    vec m{}, rw{}, e{};
    std::copy_n(mean + i, n, reinterpret_cast<float*>(&m));
    std::copy_n(raw + i, n, reinterpret_cast<float*>(&rw));
    std::copy_n(noise + i, n, reinterpret_cast<float*>(&e));
    const vec tr = vtanh(rw);
    const vec log_std = log_std_min + half * (tr + 1.f);
    const vec sd = vexp(log_std);
    const vec u = m + sd * e;
    const vec a = vtanh(u);
    // log N(u; mean, std) - log |d tanh(u)/du|, log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
    const vec t = -0.5f * e * e - log_std - constant + 2.f * (u + vsoftplus(-2.f * u));
    std::copy_n(reinterpret_cast<const float*>(&a), n, action + i);
    std::copy_n(reinterpret_cast<const float*>(&t), n, term + i);
    if (std_) {
      std::copy_n(reinterpret_cast<const float*>(&sd), n, std_ + i);
      std::copy_n(reinterpret_cast<const float*>(&tr), n, tanh_raw + i);
    }
  };
  size_t i = 0;
  for (; i + W <= count; i += W) block(i, W);
  if (i < count) block(i, count - i);
  for (int r = 0; r < rows; ++r) {
    float total = 0.f;
    for (int k = 0; k < ad; ++k) total += term[size_t(r) * ad + k];
    logp[r] = total;
  }
  s.release(scope);
}

// First layers where the inputs meet the weights: x (B x od) @ [actor | critic 1 | critic 2]'s
// observation rows, one product with the three packed side by side -> (B x 3H).
void first_layers(const float* x, int B, int od, int H, const float* actor_w,
                  const float* critic_w0, const float* critic_w1, float* product, Scratch& s) {
  const auto scope = s.mark();
  const int H3 = 3 * H;
  float* packed = s.take(size_t(od) * H3);
  for (int i = 0; i < od; ++i) {
    std::copy_n(actor_w + i * H, H, packed + i * H3);
    std::copy_n(critic_w0 + i * H, H, packed + i * H3 + H);
    std::copy_n(critic_w1 + i * H, H, packed + i * H3 + 2 * H);
  }
  gemm(false, false, B, H3, od, x, od, packed, H3, product, H3);
  s.release(scope);
}

// dW = x^T g (in x H) and db = sum of g's rows, for B rows of inputs x (B x in) and g (B x H).
void first_layer_grads(const float* x, int B, int in, int H, const float* g, float* dw, float* db) {
  gemm(true, false, in, H, B, x, in, g, H, dw, H);
  std::fill(db, db + H, 0.f);
  for (int r = 0; r < B; ++r) {
#pragma omp simd
    for (int c = 0; c < H; ++c) db[c] += g[size_t(r) * H + c];
  }
}

// x[r] = ReLU(pre[r] + extra[r % extra_rows] + bias) for rows of width H (extra may be null);
// pre and extra are rows of wider matrices, with row strides ld and extra_ld.
void relu_sum(const float* pre, int ld, const float* extra, int extra_ld, int extra_rows,
              const float* bias, int rows, int H, float* x) {
  for (int r = 0; r < rows; ++r) {
    const float *p = pre + size_t(r) * ld, *q = extra ? extra + size_t(r % extra_rows) * extra_ld : nullptr;
    float* xr = x + size_t(r) * H;
    if (q) {
#pragma omp simd
      for (int c = 0; c < H; ++c) xr[c] = std::max(p[c] + q[c] + bias[c], 0.f);
    } else {
#pragma omp simd
      for (int c = 0; c < H; ++c) xr[c] = std::max(p[c] + bias[c], 0.f);
    }
  }
}

void member_gradients(const Problem& p, int m, Scratch& s) {
  const int B = p.batch, od = p.obs, ad = p.act, H = p.hidden[0], H3 = 3 * H;
  const std::vector<int>&asz = p.actor_sizes, &csz = p.critic_sizes;
  const int an = p.actor_numel, cn = p.critic_numel;
  const size_t critic0 = size_t(p.n) * an, alpha0 = critic0 + size_t(2 * p.n) * cn;
  const size_t crow[2] = {critic0 + size_t(m) * cn, critic0 + size_t(p.n + m) * cn};
  Layers<const float> actor(p.params + size_t(m) * an, asz);
  Layers<const float> critic[2] = {{p.params + crow[0], csz}, {p.params + crow[1], csz}};
  Layers<const float> target[2] = {{p.target + crow[0] - critic0, csz},
                                   {p.target + crow[1] - critic0, csz}};
  Layers<float> gactor(p.grad + size_t(m) * an, asz);
  Layers<float> gcritic[2] = {{p.grad + crow[0], csz}, {p.grad + crow[1], csz}};
  const float log_alpha = p.params[alpha0 + m], alpha = std::exp(log_alpha);
  const float *eps2 = p.next_noise + size_t(m) * B * ad, *eps = p.noise + size_t(m) * B * ad;

  // The minibatch: this member's sampled slots of its ring buffer.
  const int64_t* index = p.index + size_t(m) * B;
  const size_t slot0 = size_t(m) * p.capacity;
  std::vector<int64_t> slots(index, index + B);
  for (auto& i : slots) i += slot0;
  float *s1 = s.take(size_t(B) * od), *a = s.take(size_t(B) * ad), *y = s.take(B);
  gather(p.obs_table, slots.data(), B, od, s1);
  gather(p.act_table, slots.data(), B, ad, a);

  // Soft Bellman target (no gradient), first, so that its memory is free for what follows:
  // y = r + gamma (1 - done) (min_k Qtarg_k(s', a') - alpha log pi(a'|s')),  a' ~ pi(.|s').
  auto scope = s.mark();
  {
    float *s2 = s.take(size_t(B) * od), *ps2 = s.take(size_t(B) * H3);
    gather(p.next_obs_table, slots.data(), B, od, s2);
    first_layers(s2, B, od, H, actor.w[0], target[0].w[0], target[1].w[0], ps2, s);
    std::vector<float*> x{s.take(size_t(B) * H)};
    relu_sum(ps2, H3, nullptr, 0, 1, actor.b[0], B, H, x[0]);
    float *out = s.take(size_t(B) * 2 * ad), *a2 = s.take(size_t(B) * ad), *logp2 = s.take(B);
    hidden_forward(actor, asz, B, x, out, s);
    squash(out, eps2, B, ad, p.log_std_min, p.log_std_max, a2, logp2, s);
    float *tmp = s.take(size_t(B) * H), *q_next[2];
    for (int k = 0; k < 2; ++k) {
      gemm(false, false, B, H, ad, a2, ad, target[k].w[0] + od * H, H, tmp, H);
      std::vector<float*> xt{s.take(size_t(B) * H)};
      relu_sum(tmp, H, ps2 + (k + 1) * H, H3, B, target[k].b[0], B, H, xt[0]);
      q_next[k] = s.take(B);
      hidden_forward(target[k], csz, B, xt, q_next[k], s);
    }
    float *r = s.take(B), *term = s.take(B);
    if (p.rewards) std::copy_n(p.rewards + size_t(m) * B, B, r);
    else gather(p.rew_table, slots.data(), B, 1, r);
    gather(p.term_table, slots.data(), B, 1, term);
    for (int i = 0; i < B; ++i) {
      const float soft_value = std::min(q_next[0][i], q_next[1][i]) - alpha * logp2[i];
      y[i] = r[i] + p.gamma * (1.f - term[i]) * soft_value;
    }
  }
  s.release(scope);

  // Actor on s: a~ ~ pi(.|s) for the actor loss.
  float* ps = s.take(size_t(B) * H3);
  first_layers(s1, B, od, H, actor.w[0], critic[0].w[0], critic[1].w[0], ps, s);
  std::vector<float*> xa{s.take(size_t(B) * H)};
  relu_sum(ps, H3, nullptr, 0, 1, actor.b[0], B, H, xa[0]);
  float* out = s.take(size_t(B) * 2 * ad);
  hidden_forward(actor, asz, B, xa, out, s);
  float *acat = s.take(size_t(2 * B) * ad), *std_ = s.take(size_t(B) * ad);
  float *tanh_raw = s.take(size_t(B) * ad), *logp = s.take(B);
  float* a_pi = acat + size_t(B) * ad;  // [a; a~]: the critics' action inputs
  std::copy_n(a, size_t(B) * ad, acat);
  squash(out, eps, B, ad, p.log_std_min, p.log_std_max, a_pi, logp, s, std_, tanh_raw);

  // One pass of each critic over [(s, a); (s, a~)]: the first half trains it, the second only
  // carries L_pi to a~.
  const int widest = *std::max_element(p.hidden.begin(), p.hidden.end());
  float* tmp = s.take(size_t(2 * B) * widest);  // later the backward passes' scratch
  std::vector<float*> xc[2];
  float* q[2];
  for (int k = 0; k < 2; ++k) {
    gemm(false, false, 2 * B, H, ad, acat, ad, critic[k].w[0] + od * H, H, tmp, H);
    xc[k].push_back(s.take(size_t(2 * B) * H));
    relu_sum(tmp, H, ps + (k + 1) * H, H3, B, critic[k].b[0], 2 * B, H, xc[k][0]);
    q[k] = s.take(2 * B);
    hidden_forward(critic[k], csz, 2 * B, xc[k], q[k], s);
  }

  // L_Q = 1/2 sum_k mean (Q_k - y)^2 -> dL/dQ_k = (Q_k - y) / B on the data rows;
  // L_pi = mean (alpha log pi(a~|s) - min_k Q_k(s, a~)) -> -1/B to the smaller critic.
  float* gq[2] = {s.take(2 * B), s.take(2 * B)};
  double critic_loss = 0, actor_loss = 0, log_prob_pi = 0;
  for (int r = 0; r < B; ++r) {
    for (int k = 0; k < 2; ++k) {
      const float error = q[k][r] - y[r];
      critic_loss += 0.5 * error * error;
      gq[k][r] = error / B;
    }
    const float q0 = q[0][B + r], q1 = q[1][B + r];
    const bool first = q0 <= q1;
    gq[0][B + r] = first ? -1.f / B : 0.f;
    gq[1][B + r] = first ? 0.f : -1.f / B;
    actor_loss += alpha * logp[r] - std::min(q0, q1);
    log_prob_pi += logp[r];
  }
  float* grad_pre[2];
  for (int k = 0; k < 2; ++k)
    grad_pre[k] = hidden_backward(critic[k], gcritic[k], csz, xc[k], 2 * B, B, gq[k], tmp);

  // Both critics' gradients reach a~ through their action rows.
  float* grad_action = s.take(size_t(B) * ad);
  for (int k = 0; k < 2; ++k)
    gemm(false, true, B, ad, H, grad_pre[k] + size_t(B) * H, H, critic[k].w[0] + od * H, H,
         grad_action, ad, k ? 1.f : 0.f);

  // Through a~ = tanh(u), u = mean + std * noise, to the actor's outputs [mean | raw log-std].
  const float alpha_b = alpha / B, half = 0.5f * (p.log_std_max - p.log_std_min);
  float* gout = s.take(size_t(B) * 2 * ad);
  for (int r = 0; r < B; ++r) {
    const size_t at = size_t(r) * ad;
    float* go = gout + size_t(r) * 2 * ad;
#pragma omp simd
    for (int i = 0; i < ad; ++i) {
      const float act = a_pi[at + i];
      const float gu = alpha_b * 2.f * act + grad_action[at + i] * (1.f - act * act);
      const float grad_log_std = gu * std_[at + i] * eps[at + i] - alpha_b;
      go[i] = gu;
      go[ad + i] = grad_log_std * half * (1.f - tanh_raw[at + i] * tanh_raw[at + i]);
    }
  }
  float* grad_actor_pre = hidden_backward(actor, gactor, asz, xa, B, B, gout, tmp);

  // First layers, from the rows that train them: the actor's from s, each critic's from (s, a),
  // straight into their places (the critics' observation rows come first).
  first_layer_grads(s1, B, od, H, grad_actor_pre, gactor.w[0], gactor.b[0]);
  for (int k = 0; k < 2; ++k) {
    first_layer_grads(s1, B, od, H, grad_pre[k], gcritic[k].w[0], gcritic[k].b[0]);
    gemm(true, false, ad, H, B, a, ad, grad_pre[k], H, gcritic[k].w[0] + od * H, H);
  }

  // L_alpha = -log_alpha (log pi + target entropy): its gradient is minus the entropy gap.
  const float entropy_gap = float(log_prob_pi / B) + p.target_entropy;
  p.grad[alpha0 + m] = -entropy_gap;
  float* metrics = p.metrics;
  metrics[0 * p.n + m] = float(critic_loss / B);
  metrics[1 * p.n + m] = float(actor_loss / B);
  metrics[2 * p.n + m] = -log_alpha * entropy_gap;
  metrics[3 * p.n + m] = alpha;
  metrics[4 * p.n + m] = -float(log_prob_pi / B);
}

// Adam (bias-corrected, no weight decay; the update of torch.optim.Adam) on count values.
void adam(float* param, const float* grad, float* exp_avg, float* exp_avg_sq, size_t count,
          float lr, float beta1, float beta2, float eps, double step) {
  const float step_size = float(lr / (1.0 - std::pow(double(beta1), step)));
  const float correction2_sqrt = float(std::sqrt(1.0 - std::pow(double(beta2), step)));
#pragma omp simd
  for (size_t i = 0; i < count; ++i) {
    const float g = grad[i];
    const float m = exp_avg[i] + (1.f - beta1) * (g - exp_avg[i]);
    const float v = exp_avg_sq[i] * beta2 + (1.f - beta2) * g * g;
    exp_avg[i] = m, exp_avg_sq[i] = v;
    param[i] -= step_size * m / (std::sqrt(v) / correction2_sqrt + eps);
  }
}

// After the gradients: Adam on [actors | critics | log_alpha], each with its step size, then
// the target critics' Polyak step.
void optimizer_step(const Problem& p, const double* reals, void* const* arrays) {
  const size_t sizes[3] = {size_t(p.n) * p.actor_numel, size_t(2 * p.n) * p.critic_numel,
                           size_t(p.n)};
  float* param = static_cast<float*>(arrays[8]);
  float *exp_avg = static_cast<float*>(arrays[12]), *exp_avg_sq = static_cast<float*>(arrays[13]);
  float* step = static_cast<float*>(arrays[14]);
  *step += 1.f;
  size_t start = 0;
  for (int part = 0; part < 3; ++part) {
    adam(param + start, p.grad + start, exp_avg + start, exp_avg_sq + start, sizes[part],
         float(reals[4 + part]), float(reals[7]), float(reals[8]), float(reals[9]), *step);
    start += sizes[part];
  }
  float* target = static_cast<float*>(arrays[9]);
  const float* critic = param + sizes[0];
  const float tau = float(reals[10]);
#pragma omp simd
  for (size_t i = 0; i < sizes[1]; ++i) target[i] += tau * (critic[i] - target[i]);
}

}  // namespace

extern "C" {

// U SAC updates of every learner, one after another: each its gradients, an Adam step of every
// parameter and the Polyak step of the target critics; the same as U calls of one update.
// dims: n, batch, obs, act, capacity, threads, updates U, hidden layers L, hidden sizes (L);
// reals: gamma, target_entropy, log_std_min, log_std_max, actor, critic and alpha step sizes,
// beta1, beta2, eps, tau;
// arrays: index (int64, U x n x batch), the five tables (observations, actions, rewards, next
// observations, terminated), rewards (U x n x batch, or null: the stored ones), noise
// (U x 2 x n x batch x act: for a', then for a~), params, target critics, grad (out), metrics
// (out, the last update's, 5 x n: critic loss, actor loss, alpha loss, alpha, entropy), Adam's
// exp_avg, exp_avg_sq and step count (a float, incremented per update).
void sac_update(const int64_t* dims, const double* reals, void* const* arrays) {
  Problem p;
  p.n = int(dims[0]), p.batch = int(dims[1]), p.obs = int(dims[2]), p.act = int(dims[3]);
  p.capacity = int(dims[4]);
  const int threads = int(dims[5]), updates = int(dims[6]);
  p.hidden.assign(dims + 8, dims + 8 + dims[7]);
  p.actor_sizes = {p.obs}, p.critic_sizes = {p.obs + p.act};
  for (int h : p.hidden) p.actor_sizes.push_back(h), p.critic_sizes.push_back(h);
  p.actor_sizes.push_back(2 * p.act), p.critic_sizes.push_back(1);
  p.actor_numel = numel(p.actor_sizes), p.critic_numel = numel(p.critic_sizes);
  p.gamma = float(reals[0]), p.target_entropy = float(reals[1]);
  p.log_std_min = float(reals[2]), p.log_std_max = float(reals[3]);
  auto in = [&](int i) { return static_cast<const float*>(arrays[i]); };
  p.obs_table = in(1), p.act_table = in(2), p.rew_table = in(3), p.next_obs_table = in(4);
  p.term_table = in(5);
  p.params = in(8), p.target = in(9);
  p.grad = static_cast<float*>(arrays[10]), p.metrics = static_cast<float*>(arrays[11]);
  const size_t draws = size_t(p.n) * p.batch, noise = draws * p.act;
  const unsigned csr = _mm_getcsr();  // the caller's denormal mode, for every worker thread
  const int workers = std::min(threads, p.n);

  for (int u = 0; u < updates; ++u) {
    p.index = static_cast<const int64_t*>(arrays[0]) + u * draws;
    p.rewards = in(6) ? in(6) + u * draws : nullptr;
    p.next_noise = in(7) + u * 2 * noise;
    p.noise = p.next_noise + noise;
    auto run = [&](int m) {
      thread_local Scratch scratch;
      scratch.reset();
      member_gradients(p, m, scratch);
    };
    if (workers <= 1) {
      for (int m = 0; m < p.n; ++m) run(m);
    } else {
#pragma omp parallel for num_threads(workers) schedule(static)
      for (int m = 0; m < p.n; ++m) {
        _mm_setcsr(csr);
        run(m);
      }
    }
    optimizer_step(p, reals, arrays);
  }
}

}  // extern "C"
