"""Which LSTM kernel trains the networks, and would a hand-written one be faster?

Issue 8 asks for the cross-validation to be made affordable. The equal-finger network's
full-batch epochs are most of its training time, so this measures one training step of the
recurrent layer (forward + backward of ``nn.LSTM`` on a full batch, the loss a fixed random
projection of the outputs) at each paper network's shape, on one torch thread, three ways in
one run:

* ``torch``: ``nn.LSTM`` as training runs it; on a CPU build with oneDNN (mkldnn) it calls
  oneDNN's fused RNN layer (``aten::mkldnn_rnn_layer`` and its backward); the profiler's share
  of those two ops in the step is printed;
* ``torch_no_onednn``: the same with ``torch.backends.mkldnn.enabled = False`` (ATen's own
  cell loop);
* ``hand_written``: an LSTM as a ``torch.autograd.Function`` written out here: the input
  projection of every time step as one matmul, one ``addmm`` and the gate nonlinearities per
  step, and a backward that keeps the per-step work to one matmul (``dG_t W_hh``) plus
  pointwise ops and forms the weight gradients as two large matmuls over all steps at the
  end. Its gradients are checked against ``nn.LSTM``'s before timing.

Each is timed ``--repeats`` times, interleaved, and the median is reported with its ratio to
``torch``. The shapes are the paper networks' (hidden sizes of their presets; B sequences of
T samples: the equal-finger network sees 3 finger sequences per grasp).

    python benchmarks/bench_lstm_kernel.py --json docs/results/bench_lstm_kernel.json
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from _meta import run_meta, write_json
from torch import nn

from gripstate.training import preset

GRASPS, T = 48, 330  # a fold's training grasps; the default dataset's padded length


class HandWrittenLSTM(torch.autograd.Function):
    """One LSTM layer, batch first: x (B, T, D) -> h (B, T, H); torch's gate order i, f, g, o.

    Forward, per step t (gates G_t = x_t W_ih^T + b + h_{t-1} W_hh^T, (B, 4H)):
        i, f, o = sigmoid(G_t[i, f, o]);  g = tanh(G_t[g])
        c_t = f c_{t-1} + i g;  h_t = o tanh(c_t)
    Backward, per step (dh_t includes dG_{t+1} W_hh):
        dc_t += dh_t o (1 - tanh^2 c_t);  dG_t = [dc_t g i(1-i), dc_t c_{t-1} f(1-f),
        dc_t i (1-g^2), dh_t tanh(c_t) o(1-o)];  dc_{t-1} = dc_t f
    then dW_hh = sum_t dG_t^T h_{t-1}, dW_ih = sum_t dG_t^T x_t, db = sum_t dG_t.
    """

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh):  # noqa: D102
        B, T_, D = x.shape
        H = w_hh.shape[1]
        xs = x.transpose(0, 1).reshape(T_ * B, D)
        acts = torch.addmm(b_ih + b_hh, xs, w_ih.t()).view(T_, B, 4 * H)  # (T, B, 4H)
        cs = torch.zeros(T_ + 1, B, H)
        hs = torch.zeros(T_ + 1, B, H)
        tcs = torch.empty(T_, B, H)
        w_t = w_hh.t()
        for t in range(T_):
            g = acts[t].addmm_(hs[t], w_t)
            torch.sigmoid_(g[:, : 2 * H])
            torch.tanh_(g[:, 2 * H : 3 * H])
            torch.sigmoid_(g[:, 3 * H :])
            i, f, gg, o = g.split(H, 1)
            c = torch.mul(f, cs[t], out=cs[t + 1]).addcmul_(i, gg)
            torch.mul(o, torch.tanh(c, out=tcs[t]), out=hs[t + 1])
        ctx.save_for_backward(x, w_ih, w_hh, acts, cs, hs, tcs)
        return hs[1:].transpose(0, 1)

    @staticmethod
    def backward(ctx, dh_out):  # noqa: D102
        x, w_ih, w_hh, acts, cs, hs, tcs = ctx.saved_tensors
        T_, B, G = acts.shape
        H = G // 4
        dh_all = dh_out.transpose(0, 1).contiguous()  # (T, B, H)
        dG = torch.empty(T_, B, G)
        dc = torch.zeros(B, H)
        for t in range(T_ - 1, -1, -1):
            dh = dh_all[t]
            if t < T_ - 1:
                dh.addmm_(dG[t + 1], w_hh)
            i, f, gg, o = acts[t].split(H, 1)
            tc = tcs[t]
            di, df, dg, do = dG[t].split(H, 1)
            dc.addcmul_(dh * o, 1.0 - tc * tc)
            torch.mul(dh, tc, out=do).mul_(o * (1.0 - o))
            torch.mul(dc, gg, out=di).mul_(i * (1.0 - i))
            torch.mul(dc, cs[t], out=df).mul_(f * (1.0 - f))
            torch.mul(dc, i, out=dg).mul_(1.0 - gg * gg)
            dc.mul_(f)
        dGf = dG.view(T_ * B, G)
        d_w_hh = dGf.t() @ hs[:-1].reshape(T_ * B, H)
        d_w_ih = dGf.t() @ x.transpose(0, 1).reshape(T_ * B, -1)
        db = dGf.sum(0)
        dx = (dGf @ w_ih).view(T_, B, -1).transpose(0, 1)
        return dx, d_w_ih, d_w_hh, db, db


def shapes() -> dict[str, tuple[int, int, int]]:
    """(B, D_in, H) of each paper network's recurrent layer on a fold of 48 grasps."""
    out = {}
    for name, B, d_in in (("equal-finger", 3 * GRASPS, 4), ("entire-hand", GRASPS, 12)):
        net = preset(name).network
        out[name] = (B, d_in, net.hidden)
    return out


def measure(name: str, B: int, D: int, H: int, repeats: int) -> dict:
    """Time the three ways at one shape (see the module docstring)."""
    x = torch.randn(B, T, D)
    lstm = nn.LSTM(D, H, batch_first=True)
    w = torch.randn(B, T, H)
    params = list(lstm.parameters())

    def hand():
        return HandWrittenLSTM.apply(x, *params)

    y_ref = lstm(x)[0]
    g_ref = torch.autograd.grad((y_ref * w).sum(), params)
    g_hand = torch.autograd.grad((hand() * w).sum(), params)
    grad_rel = max(
        float((a - b).abs().max() / a.abs().max()) for a, b in zip(g_ref, g_hand, strict=True)
    )
    assert grad_rel < 1e-4, f"{name}: hand-written gradients differ by {grad_rel:.2e}"

    def step(forward, onednn=True):
        torch.backends.mkldnn.enabled = onednn
        t0 = time.perf_counter()
        (forward() * w).sum().backward()
        dt = time.perf_counter() - t0
        torch.backends.mkldnn.enabled = True
        return dt

    ways = {
        "torch": lambda: step(lambda: lstm(x)[0]),
        "torch_no_onednn": lambda: step(lambda: lstm(x)[0], onednn=False),
        "hand_written": lambda: step(hand),
    }
    for f in ways.values():  # warm up
        f()
    times = {k: [] for k in ways}
    for _ in range(repeats):
        for k, f in ways.items():
            times[k].append(f())
    with torch.autograd.profiler.profile() as prof:
        (lstm(x)[0] * w).sum().backward()
    total = sum(e.self_cpu_time_total for e in prof.key_averages())
    onednn = sum(e.self_cpu_time_total for e in prof.key_averages() if "mkldnn_rnn_layer" in e.key)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(
        f"{name} (B={B}, T={T}, D={D}, H={H}): torch {med['torch'] * 1e3:.0f} ms "
        f"(oneDNN RNN ops {100 * onednn / total:.0f} % of it), without oneDNN "
        f"{med['torch_no_onednn'] * 1e3:.0f} ms, hand-written "
        f"{med['hand_written'] * 1e3:.0f} ms: speed "
        f"{med['torch'] / med['hand_written']:.2f}x of torch's",
        flush=True,
    )
    return {
        "batch": B,
        "steps": T,
        "inputs": D,
        "hidden": H,
        "seconds": times,
        "median_seconds": med,
        "ratio_to_torch": {k: med["torch"] / v for k, v in med.items()},
        "onednn_share_of_torch_step": onednn / total if total else 0.0,
        "hand_written_grad_rel_error": grad_rel,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    meta = run_meta(("gripstate", "numpy", "torch"))
    torch.manual_seed(0)
    models = {name: measure(name, B, D, H, args.repeats) for name, (B, D, H) in shapes().items()}
    if args.json:
        write_json(args.json, meta, {"threads": 1, "models": models})


if __name__ == "__main__":
    main()
