// One SAC update on a CPU: the gradients of SAC.compute_gradients, then Adam and the target step.
//
// At (64, 64) networks and batch 256 an update is about 20 small matrix products; with torch
// ops around them, framework overhead costs more than the products (bench/sac.py). Here the
// products go straight to the BLAS that torch ships (MKL's sgemm_, found in libtorch_cpu), and
// everything between them is a plain loop that the compiler vectorizes. Built and loaded by
// transfer/common/native.py; tests/test_sac.py checks one update of it against the torch ops.
//
// Layout (as transfer/sac.py): params = [actors (n rows) | critics (2n rows: critic 1 of each
// learner, then critic 2) | log_alpha (n)], each network row its layers' (weight (in, out)
// row-major, bias (out)) in order. The critics' first layer takes (s, a): observation rows first.
// All arrays are contiguous float32; every row-major matrix has the row stride given beside it.

#include <xmmintrin.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

extern "C" void sgemm_(const char*, const char*, const int*, const int*, const int*, const float*,
                       const float*, const int*, const float*, const int*, const float*, float*,
                       const int*);
extern "C" int MKL_Set_Num_Threads_Local(int);

namespace {

// Row-major C (M x N) = op(A) op(B) + beta C: column-major BLAS computes C^T = op(B)^T op(A)^T.
void gemm(bool ta, bool tb, int M, int N, int K, const float* A, int lda, const float* B, int ldb,
          float* C, int ldc, float beta = 0.f) {
  const char ca = ta ? 'T' : 'N', cb = tb ? 'T' : 'N';
  const float one = 1.f;
  sgemm_(&cb, &ca, &N, &M, &K, &one, B, &ldb, A, &lda, &beta, C, &ldc);
}

float softplus(float x) { return std::max(x, 0.f) + std::log1p(std::exp(-std::fabs(x))); }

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
void squash(const float* out, const float* noise, int rows, int ad, float log_std_min,
            float log_std_max, float* action, float* logp, float* std_ = nullptr,
            float* tanh_raw = nullptr) {
  const float half = 0.5f * (log_std_max - log_std_min);
  const float half_log_2pi = 0.5f * std::log(2.f * float(M_PI)), log2 = std::log(2.f);
  for (int r = 0; r < rows; ++r) {
    const float *o = out + size_t(r) * 2 * ad, *e = noise + size_t(r) * ad;
    float* a = action + size_t(r) * ad;
    float total = 0.f;
#pragma omp simd reduction(+ : total)
    for (int i = 0; i < ad; ++i) {
      const float tr = std::tanh(o[ad + i]);
      const float log_std = log_std_min + half * (tr + 1.f);
      const float sd = std::exp(log_std);
      const float u = o[i] + sd * e[i];
      a[i] = std::tanh(u);
      if (std_) std_[size_t(r) * ad + i] = sd, tanh_raw[size_t(r) * ad + i] = tr;
      // log N(u; mean, std) - log |d tanh(u)/du|, log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u))
      total += -0.5f * e[i] * e[i] - log_std - half_log_2pi - 2.f * (log2 - u - softplus(-2.f * u));
    }
    logp[r] = total;
  }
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
    squash(out, eps2, B, ad, p.log_std_min, p.log_std_max, a2, logp2);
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
  squash(out, eps, B, ad, p.log_std_min, p.log_std_max, a_pi, logp, std_, tanh_raw);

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

}  // namespace

extern "C" {

// One SAC update of every learner: gradients, an Adam step of every parameter, and the Polyak
// step of the target critics.
// dims: n, batch, obs, act, capacity, threads, hidden layers L, hidden sizes (L);
// reals: gamma, target_entropy, log_std_min, log_std_max, actor, critic and alpha step sizes,
// beta1, beta2, eps, tau;
// arrays: index (int64), the five tables (observations, actions, rewards, next observations,
// terminated), rewards (or null), noise (2 x n x batch x act: for a', then for a~), params,
// target critics, grad (out), metrics (out, 5 x n: critic loss, actor loss, alpha loss, alpha,
// entropy), Adam's exp_avg, exp_avg_sq and step count (a float, incremented here).
void sac_update(const int64_t* dims, const double* reals, void* const* arrays) {
  Problem p;
  p.n = int(dims[0]), p.batch = int(dims[1]), p.obs = int(dims[2]), p.act = int(dims[3]);
  p.capacity = int(dims[4]);
  const int threads = int(dims[5]);
  p.hidden.assign(dims + 7, dims + 7 + dims[6]);
  p.actor_sizes = {p.obs}, p.critic_sizes = {p.obs + p.act};
  for (int h : p.hidden) p.actor_sizes.push_back(h), p.critic_sizes.push_back(h);
  p.actor_sizes.push_back(2 * p.act), p.critic_sizes.push_back(1);
  p.actor_numel = numel(p.actor_sizes), p.critic_numel = numel(p.critic_sizes);
  p.gamma = float(reals[0]), p.target_entropy = float(reals[1]);
  p.log_std_min = float(reals[2]), p.log_std_max = float(reals[3]);
  auto in = [&](int i) { return static_cast<const float*>(arrays[i]); };
  p.index = static_cast<const int64_t*>(arrays[0]);
  p.obs_table = in(1), p.act_table = in(2), p.rew_table = in(3), p.next_obs_table = in(4);
  p.term_table = in(5), p.rewards = in(6), p.next_noise = in(7);
  p.noise = p.next_noise + size_t(p.n) * p.batch * p.act;
  p.params = in(8), p.target = in(9);
  p.grad = static_cast<float*>(arrays[10]), p.metrics = static_cast<float*>(arrays[11]);

  const unsigned csr = _mm_getcsr();  // the caller's denormal mode, for every worker thread
  auto run = [&](int m) {
    thread_local Scratch scratch;
    scratch.reset();
    member_gradients(p, m, scratch);
  };
  const int workers = std::min(threads, p.n);
  if (workers <= 1) {
    MKL_Set_Num_Threads_Local(threads);
    for (int m = 0; m < p.n; ++m) run(m);
    MKL_Set_Num_Threads_Local(0);
  } else {
#pragma omp parallel for num_threads(workers) schedule(static)
    for (int m = 0; m < p.n; ++m) {
      _mm_setcsr(csr);
      MKL_Set_Num_Threads_Local(1);
      run(m);
    }
  }

  // Adam on [actors | critics | log_alpha], each with its step size, then the targets.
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

}  // extern "C"
