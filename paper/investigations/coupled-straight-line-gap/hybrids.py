"""Straight line (SL) vs the paper-profile dppo coupled policy: hybrids on the store's 20 held-out episodes.

The run store keeps no checkpoint of a completed run, so the learned policy's *actions* are not available.
What is kept: its held-out episode sums (evaluations.csv.gz) and the positions of one deterministic
in-training evaluation episode of the final policy (slots.csv.gz, episode 1999). This script replays that
trajectory in the environment (PD tracking, the HeuristicPolicy's gains) with the SL's RIS phases and time
shares, so the trajectory decision is swapped in on its own; every score is the core's own reward.

    python paper/investigations/coupled-straight-line-gap/hybrids.py [EPISODES [RUN_DIR]]

RUN_DIR: a paper-profile coupled run of the store (default: the dppo seed-0 run this file was written for).

Deterministic: the environment seeds are seed_int(0, EVAL_STREAM, k), k < EPISODES (the store's), the random
policy's generator is seed_int(env_seed, 1) per copy (as reference_table).
"""
import pathlib
import sys

import numpy as np
import pandas as pd

from reprolib.env.layout import encode_action
from reprolib.env.policies import HeuristicPolicy, equal_share_demand
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM, _copy_seeds
from reprolib.learners.train import make_uav_core

ROOT = pathlib.Path(__file__).resolve().parents[3]
RUN = ROOT / "paper/results/paper/coupled/414beb14e4005c163bbf"
KEYS = ["throughput_bits", "relayed_bits", "relay_capacity_bits", "offloaded_bits", "computed_bits", "energy_fly_j",
        "energy_ue_tx_j", "energy_relay_tx_j"]
SHARES = ["tau_o", "tau_r"]  # per-UAV slot sums of the time shares [s]; the store's records do not keep them


def learned_reference(dt: float, q0, v0):
    """q, v, a [N+1|N, U, 3] that reproduce the recorded positions under q+ = q + v dt + a dt^2 / 2."""
    d = pd.read_csv(RUN / "slots.csv.gz")
    pos = d.pivot_table(index="slot", columns="agent", values=["position_x", "position_y", "position_z"])
    q = np.stack([pos[f"position_{c}"].to_numpy() for c in "xyz"], -1)  # [N, U, 3] after slots 1..N
    q = np.concatenate([q0[None], q])
    v = [v0]
    for n in range(len(q) - 1):  # trapezoid rule of the kinematics: q[n+1] - q[n] = dt (v[n] + v[n+1]) / 2
        v.append(2.0 * (q[n + 1] - q[n]) / dt - v[n])
    v = np.stack(v)
    return q, v, np.diff(v, axis=0) / dt


class Tracking(HeuristicPolicy):
    """HeuristicPolicy (aligned RIS, equal shares) flying a given reference q, v, a instead of the plan.

    ``mix``: which coordinates follow the reference (the rest follow the straight-line plan), e.g. "xy".
    """

    def __init__(self, core, ref, mix="xyz"):
        super().__init__(core)
        q, v, a = (x.copy() for x in (core.plan["q"], core.plan["v"], core.plan["a"]))
        for i, c in enumerate("xyz"):
            if c in mix:
                q[..., i], v[..., i], a[..., i] = ref[0][..., i], ref[1][..., i], ref[2][..., i]
        self.ref = dict(q=q, v=v, a=a)

    def __call__(self, obs=None):
        c = self.core
        base = super().__call__(obs)
        t = min(c.t, c.horizon - 1)
        r = self.ref
        accel = np.clip(r["a"][t] + self.kp * (r["q"][t] - c.q) + self.kd * (r["v"][t] - c.v),
                        -c.scn.a_max, c.scn.a_max)
        d_o, d_r = equal_share_demand(c)
        shape = (c.batch, c.num_agents, c.scn.num_ues)
        enc = encode_action(c.act_layout, c.scn, accel, np.full(shape, d_o), np.full(shape, d_r),
                            np.zeros((c.batch, c.num_agents, c.scn.num_ris)))
        sl = c.act_layout.slices()["accel"]
        base[..., sl] = enc[..., sl]
        return base


def block(base, blocks, other, core):
    sl = core.act_layout.slices()

    def act(obs):
        a = np.array(base(obs), np.float64)
        b = other(obs)
        for k in blocks:
            a[..., sl[k]] = b[..., sl[k]]
        return a
    return act


def partly_random(base, rand, frac, core):
    """``base`` with a fixed seeded fraction ``frac`` of each UAV's RIS phase entries taken from ``rand``."""
    sl = core.act_layout.slices()["phase"]
    mask = np.random.default_rng(seed_int(0, 7, int(frac * 100))).random((core.num_agents, sl.stop - sl.start)) < frac

    def act(obs):
        a = np.array(base(obs), np.float64)
        ph = a[..., sl]
        ph[..., mask] = rand(obs)[..., sl][..., mask]
        a[..., sl] = ph
        return a
    return act


def run(core, act, seeds):
    obs = core.reset(seed=_copy_seeds(seeds))
    ret = np.zeros(len(seeds))
    sums = {k: np.zeros(len(seeds)) for k in KEYS + SHARES}
    slot_r, track = [], []
    for _ in range(core.horizon):
        a = act(obs)
        obs, r, _, info = core.step(a)
        r = np.asarray(r, np.float64)
        ret += r.sum(-1)
        slot_r.append(r.mean())
        for k in KEYS + SHARES:
            sums[k] += np.asarray(info[k], np.float64).sum(-1)
        track.append(np.asarray(info["position"]))
    return ret, sums, np.array(slot_r), np.stack(track, 1)  # track [B, N, U, 3]


def main(n_ep=20):
    seeds = [seed_int(0, EVAL_STREAM, k) for k in range(n_ep)]
    core = make_uav_core(len(seeds), 0, "coupled", auto_reset=False)
    core.reset(seed=_copy_seeds(seeds))
    ref = learned_reference(core.scn.slot_duration, core.q[0].copy(), core.v[0].copy())
    rngs = [np.random.default_rng(seed_int(s, 1)) for s in seeds]
    rand = lambda obs: np.concatenate([g.uniform(-1, 1, (1, core.num_agents, core.act_dim)) for g in rngs])
    zero = lambda obs: np.zeros((core.batch, core.num_agents, core.act_dim))
    pols = {
        "SL": lambda: HeuristicPolicy(core),
        "SL + learned trajectory": lambda: Tracking(core, ref),
        "SL + learned xy (SL altitude)": lambda: Tracking(core, ref, "xy"),
        "SL + learned altitude (SL xy)": lambda: Tracking(core, ref, "z"),
        "SL + learned trajectory + random phases": lambda: block(Tracking(core, ref), ["phase"], rand, core),
        "SL + learned trajectory + 25% random phases": lambda: partly_random(Tracking(core, ref), rand, 0.25, core),
        "SL + learned trajectory + 50% random phases": lambda: partly_random(Tracking(core, ref), rand, 0.5, core),
        "SL + learned trajectory + 75% random phases": lambda: partly_random(Tracking(core, ref), rand, 0.75, core),
        "SL + learned trajectory + zero phases": lambda: block(Tracking(core, ref), ["phase"], zero, core),
        "SL + random phases": lambda: block(HeuristicPolicy(core), ["phase"], rand, core),
        "SL + zero phases": lambda: block(HeuristicPolicy(core), ["phase"], zero, core),
        "random": lambda: rand,
    }
    rows, slots = [], {}
    for name, make in pols.items():
        for g, s in zip(rngs, seeds):  # every policy's random draws start from the same state
            g.bit_generator.state = np.random.default_rng(seed_int(s, 1)).bit_generator.state
        ret, sums, slot_r, track = run(core, make(), seeds)
        slots[name] = slot_r
        # how closely the full replay follows the recorded positions (first episode)
        err = np.linalg.norm(track[0] - ref[0][1:], axis=-1).max() if name == "SL + learned trajectory" else np.nan
        rows.append({"policy": name, "return": ret.mean(), "sd": ret.std(ddof=1),
                     **{k: v.mean() for k, v in sums.items()}, "max_track_err_m": err})
    ev = pd.read_csv(RUN / "evaluations.csv.gz")
    ev = ev[(ev.policy_episode == ev.policy_episode.max()) & (ev.episode < n_ep)]
    for act in ("mode", "sampled"):
        e = ev[ev.action == act]
        rows.append({"policy": f"learned {act} (store record)", "return": e["return"].mean(),
                     "sd": e["return"].std(ddof=1), **{k: e[k].mean() for k in KEYS}})
    df = pd.DataFrame(rows)
    # relay energy = sum_k tau^R ||w||^2 = min(busy, P_ave dt / P_max * P_max) = min(busy, 0.5 s) x 1 W per UAV-slot
    # (mapping.beam_power, rule "average"), so with busy < 0.5 s it is the relay time in seconds; the
    # UE transmit energy is 0.1 W x sum tau^o. Both give the learned policy's share totals from its records.
    df["relay_Mbit_per_relay_s"] = df["relayed_bits"] / df["energy_relay_tx_j"] / 1e6
    df["offload_Mbit_per_ue_J"] = df["offloaded_bits"] / df["energy_ue_tx_j"] / 1e6
    for k in KEYS:
        if k.endswith("bits"):
            df[k] = df[k] / 1e9
    df["energy_fly_j"] /= 1e3
    pd.set_option("display.width", 250)
    print("bits in Gbit, energies in kJ, summed over the 10 UAVs and 100 slots; mean over", n_ep, "episodes")
    print(df.round(4).to_string(index=False))
    d = pd.read_csv(RUN / "slots.csv.gz")
    lr = d.groupby("slot")["reward"].sum().to_numpy() / core.num_agents
    print("\nmean reward per UAV by 10-slot block (learned: the recorded in-training evaluation episode)")
    blk = lambda x: " ".join(f"{v:5.2f}" for v in x.reshape(10, 10).sum(1))
    print(f"{'learned (slots.csv)':40s}", blk(lr))
    for name in ("SL", "SL + learned trajectory"):
        print(f"{name:40s}", blk(slots[name]))
    progression()


def progression():
    """The stored policies' held-out sums over training (mode actions, all 20 episodes)."""
    ev = pd.read_csv(RUN / "evaluations.csv.gz")
    g = ev[ev.action == "mode"].groupby("policy_episode")[KEYS[:1] + ["relayed_bits", "energy_fly_j",
                                                                    "energy_relay_tx_j", "return"]].mean()
    out = pd.DataFrame({"return": g["return"], "throughput_Gbit": g["throughput_bits"] / 1e9,
                        "relayed_Gbit": g["relayed_bits"] / 1e9,
                        "relay_Mbit_per_relay_s": g["relayed_bits"] / g["energy_relay_tx_j"] / 1e6,
                        "energy_fly_kJ": g["energy_fly_j"] / 1e3})
    print("\nlearned mode over training (store records, 20 held-out episodes)")
    print(out.round(3).to_string())


if __name__ == "__main__":
    if len(sys.argv) > 2:
        RUN = pathlib.Path(sys.argv[2]).resolve()
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
