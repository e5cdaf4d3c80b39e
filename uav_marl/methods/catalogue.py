"""The built-in catalogue: the paper's methods, the heuristics beyond it, the privileged references
and the learned variants, each one ``register`` call with the provenance of its settings beside it.
Settings found by a tuning study are data, in ``tuned.json`` (the study, how its trial was chosen,
the values), read here by method name."""

from __future__ import annotations

import json
from pathlib import Path

from uav_marl.methods.registry import register

#: Settings found by the tuning studies, by the method that uses them (``tuned.json``).
TUNED = {name: entry["params"] for name, entry in
         json.loads((Path(__file__).with_name("tuned.json")).read_text()).items()}
TUNED_PLANNER = TUNED["planner-filter"]
TUNED_ACO_FILTER = TUNED["aco-filter"]
TUNED_ACMOMMT_FILTER = TUNED["acmommt-filter"]
TUNED_MAPPO = TUNED["mappo-tuned"]

_HEURISTICS = (
    ("random", "baselines.base:RandomController", "baselines.base:NoParams",
     "uniform over the available actions (the paper's Random)"),
    ("acmommt", "baselines.acmommt:ACMOMMTController", "baselines.acmommt:ACMOMMTParams",
     "A-CMOMMT force vectors (Parker 2002), the paper's baseline"),
    ("aco", "baselines.aco:ACOController", "baselines.aco:ACOParams",
     "ant-colony pheromone search with a tracking override, the paper's baseline"),
    ("lawnmower", "baselines.lawnmower:LawnmowerController", "baselines.lawnmower:LawnmowerParams",
     "boustrophedon strips with target following (beyond the paper)"),
    ("greedy", "baselines.greedy:GreedyController", "baselines.greedy:GreedyParams",
     "greedy expected-information move (beyond the paper)"),
)
for _name, _controller, _params, _text in _HEURISTICS:
    register(_name, kind="heuristic", predictor=_controller, params=_params,
             sampler=f"tuning.samplers:sample_{_name}_params", description=_text)

# Beyond the paper (issue 31): the heuristics on a Bayes filter of the same readings
# (``ScenarioConfig.belief_filter``, ``uav_marl.sim.belief.filter_step``), each UAV's own (``local``).
# acmommt-filter and aco-filter: the best trial of their studies (``uav-marl tune --metric sum
# --scenario train --uavs 5 --episodes 8``, 30 trials, ``results/tuning/<method>__train__sum``).
# planner-filter: trial 9 of the two-objective study ``planner-filter__train__pareto`` (40 trials, same
# episodes), the Pareto trial with the most exploration among those observing at least 0.12 above
# the better of A-CMOMMT and ACO on the same episodes (a rule fixed before the study ran;
# ``results/ceiling/README.md``).
_FILTER = {"belief_filter": "local"}
register("planner-filter", kind="heuristic", predictor="baselines.planner:PlannerController",
         params="baselines.planner:PlannerParams", sampler="tuning.samplers:sample_planner_params",
         defaults=TUNED_PLANNER, overrides=_FILTER,
         description="max-coverage planner on each UAV's filtered belief, slack spent on stale cells "
                     "(beyond the paper)")
register("acmommt-filter", variant_of="acmommt", defaults={"belief": "filter", **TUNED_ACMOMMT_FILTER},
         overrides=_FILTER, sampler="tuning.samplers:sample_acmommt_filter_params",
         description="A-CMOMMT reading each UAV's filtered belief instead of the paper's map (beyond the paper)")
register("aco-filter", variant_of="aco", defaults={"belief": "filter", **TUNED_ACO_FILTER}, overrides=_FILTER,
         sampler="tuning.samplers:sample_aco_filter_params",
         description="ACO reading each UAV's filtered belief instead of the paper's map (beyond the paper)")
# Privileged references (kind "reference", ``baselines.references``): they read the truth and show
# what is possible; never contenders, never teachers. The planner's are planner-filter's settings:
# the belief is the only difference.
_REFERENCES = (
    ("ref-truth", "TruthPlanner", "baselines.planner:PlannerParams", TUNED_PLANNER,
     "REFERENCE: the max-coverage planner on the true targets"),
    ("ref-indisc", "InDiscPlanner", "baselines.references:InDiscParams", {**TUNED_PLANNER, "memory": 10},
     "REFERENCE: the planner on the targets seen inside the UAVs' discs (perfect detection), remembered 10 steps"),
    ("ref-indisc-m0", "InDiscPlanner", "baselines.references:InDiscParams", {**TUNED_PLANNER, "memory": 0},
     "REFERENCE: the planner on the targets inside the UAVs' discs now (perfect detection, no memory)"),
    ("ref-bound", "CoverageBound", "baselines.base:NoParams", {},
     "REFERENCE: per-step upper bound of the observation rate (best disc placement each step; unreachable)"),
)
for _name, _cls, _params, _defaults, _text in _REFERENCES:
    register(_name, kind="reference", predictor=f"baselines.references:{_cls}", params=_params, defaults=_defaults,
             description=_text, quick=_name in ("ref-truth", "ref-bound"))

_PPO = "stable_baselines3:PPO"
_RPPO = "sb3_contrib:RecurrentPPO"
_POLICY = "uav_marl.policy.networks:MaskedActorCriticPolicy"
_RPOLICY = "uav_marl.policy.networks:MaskedRecurrentActorCriticPolicy"
_LEARNED = (
    ("ippo", _PPO, _POLICY, False, False, 1.0, "PPO with parameter sharing, critic on the window"),
    ("rippo", _RPPO, _RPOLICY, False, True, 1.6, "IPPO with an LSTM (the paper: GRU)"),
    ("mappo", _PPO, _POLICY, True, False, 1.9, "PPO with parameter sharing, centralised critic"),
    ("rmappo", _RPPO, _RPOLICY, True, True, 2.4, "MAPPO with an LSTM (the paper: GRU)"),
)
for _name, _algo, _policy, _central, _recurrent, _cost, _text in _LEARNED:
    register(_name, kind="learned", params="uav_marl.learn.runs:TrainParams",
             sampler="tuning.samplers:sample_ppo_params", algorithm=_algo, policy=_policy,
             centralised=_central, recurrent=_recurrent, cost=_cost, description=_text)

# Beyond the paper (issue 12), with the paper's PPO settings: the ablation's best combination for
# MAPPO (``results/ablations``), each target's tracking reward shared among the UAVs that observe it
# and exploration paid per step for the stale cells a UAV refreshes. Tuned in ``results/tuning``.
register("mappo-shared-refresh", variant_of="mappo",
         overrides={"tracking_reward": "shared", "exploration_reward": "refresh"},
         description="MAPPO trained on the shared tracking and the refresh exploration reward (beyond the paper)")
# Its best trial (mappo-shared-refresh__train__sum, trial 22: 40 finished trials x 5x10^4 steps,
# ``results/tuning/README.md``), trained longer on 3 seeds and shipped in ``results/models/mappo-tuned``.
register("mappo-tuned", variant_of="mappo-shared-refresh", defaults=TUNED_MAPPO,
         description="mappo-shared-refresh with the tuning study's best PPO settings (beyond the paper)")

# Imitation warm-start (issue 17, ``uav_marl.learn.imitation``, ``results/kickstart``): mappo-tuned's network
# and reward, first cloned on A-CMOMMT's demonstrations; ``-bc`` stops there, ``-kick`` then
# fine-tunes with PPO, a critic warm-up and a decaying distillation term towards the teacher.
# Fine-tuning settings (a pilot at 5x10^4 steps: one distillation pass per rollout lost the clone
# within 4x10^4 steps, as many passes as PPO's epochs held it; ``results/kickstart/README.md``).
KICK = {
    "learning_rate": 1e-4,
    "n_epochs": 5,
    "clip_range": 0.1,
    "critic_warmup": 20_000,
    "distill_coef": 1.0,
    "distill_until": 500_000,
    "distill_epochs": 5,
}
for _teacher, _suffix in (("acmommt", ""), ("aco", "-aco")):
    register(f"mappo-bc{_suffix}", variant_of="mappo-tuned", defaults={"teacher": _teacher}, timesteps=0, cost=0.2,
             sampler="tuning.samplers:sample_bc_params",
             description=f"mappo-tuned's policy cloned on {_teacher}'s demonstrations, no RL (beyond the paper)")
    register(f"mappo-kick{_suffix}", variant_of=f"mappo-bc{_suffix}", defaults=KICK, timesteps=300_000, cost=3.0,
             sampler="tuning.samplers:sample_kick_params",
             description=f"mappo-bc{_suffix}, then PPO with a critic warm-up and a decaying distillation to "
                         f"{_teacher} (beyond the paper)")
# The 10^6-step mappo-kick-aco runs collapsed as the distillation weight faded through 0.3 -> 0
# (``results/kickstart/README.md``): here it decays to a floor of 0.5 at 2x10^5 steps and stays there.
KICK_FLOOR = {**KICK, "distill_until": 200_000, "distill_floor": 0.5}
register("mappo-kick-aco-floor", variant_of="mappo-bc-aco", defaults=KICK_FLOOR, timesteps=400_000, cost=4.0,
         sampler="tuning.samplers:sample_kick_params",
         description="mappo-kick-aco with the distillation to ACO kept at a floor of 0.5 (beyond the paper)")
# DAgger (Ross et al. 2011) from the clone: the learner acts, ACO labels its states, and only the
# distillation moves the actor (PPO fits the critic alone); no reinforcement learning of the actor.
# 640 demonstration episodes (pilots on validation seeds: held-out agreement 0.89-0.90 against
# 0.85-0.86 from 160; ``results/kickstart/README.md``).
DAGGER = {**KICK, "bc_episodes": 640, "learning_rate": 3e-4, "critic_warmup": 0,
          "distill_floor": KICK["distill_coef"], "dagger_until": 10**9}
register("mappo-dagger-aco", variant_of="mappo-bc-aco", defaults=DAGGER, timesteps=100_000, cost=1.0,
         sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc-aco, then DAgger on ACO's actions in the learner's own states (beyond the paper)")
register("mappo-dagger", variant_of="mappo-bc", defaults=DAGGER, timesteps=100_000, cost=1.0,
         sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc, then DAgger on A-CMOMMT's actions in the learner's own states (beyond the paper)")
# Then PPO: DAgger for 10^5 steps (the critic fitted meanwhile), then PPO at DAgger's step size
# with the distillation weight falling to a floor of 0.5 at 3x10^5 steps, on a training reward that
# pays exploration ten times as much (w_explore 10). On mappo-tuned's reward the refresh term is
# about 2% of a teacher's return (ACO: tracking 491, refresh 10.8, overlap -49 per UAV and episode),
# and PPO on it trades exploration for observation (``results/kickstart/README.md``); at 10 it is
# about a fifth.
DAGGER_KICK = {**DAGGER, "dagger_until": 100_000, "distill_until": 300_000, "distill_floor": 0.5}
register("mappo-dagger-kick-aco", variant_of="mappo-dagger-aco", defaults=DAGGER_KICK, overrides={"w_explore": 10.0},
         timesteps=300_000, cost=3.0, sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-aco, then PPO with a distillation floor on a reward paying exploration "
                     "ten times (beyond the paper)")

# The same DAgger, then the same PPO, on the finite-horizon task the metrics measure: the clock
# ``t / T`` in the observation and the critic's state, the time limit terminal (no bootstrap), and
# exploration paid as the exploration rate (9) itself accrues (``exploration_reward="coverage"``).
# w_explore 100 prices the exchange between the rates a little above the one the two heuristics
# make (A-CMOMMT -> ACO: -0.006 observation for +0.022 exploration on held-out seeds): one unit of
# observation is worth about 818 of the shared tracking reward per UAV and episode, one of
# exploration 2.76 w_explore, so the two trade evenly at w_explore = 80 (``results/kickstart/README.md``).
CLOCK_OVERRIDES = {"obs_clock": True, "exploration_reward": "coverage", "w_explore": 100.0}
register("mappo-dagger-kick-aco-clock", variant_of="mappo-dagger-aco", defaults=DAGGER_KICK,
         overrides=CLOCK_OVERRIDES,
         timesteps=300_000, cost=3.0, sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-kick-aco on the finite-horizon task: the clock observed, the exploration "
                     "rate as reward (beyond the paper)")
# mappo-dagger-aco, then one step of policy iteration on a critic of each UAV's own action fitted on
# branched worlds (``uav_marl.learn.improve``): 400 labelled episodes, the exploration gain weighted 0.6,
# tau 0.2 (the pilot ``pilot-fpi``'s settings, fixed on seed 0's validation episodes; results/kickstart).
register("mappo-fpi-aco", variant_of="mappo-dagger-aco", defaults={**DAGGER, "improve_episodes": 400},
         cost=5.0, quick=True,
         description="mappo-dagger-aco, then one soft policy-iteration step on a critic fitted on branched "
                     "worlds, merged exactly into a policy of twice the width (beyond the paper)")

# Beyond the paper (issue 35): the observation that carries the filtered belief, the window (11x11)
# of each UAV's own filter beside the paper's channels and the clock.
FILTER_OBSERVATION = {"belief_filter": "local", "obs_filter": True, "obs_clock": True, "obs_size": 11}
# The student sees what its teacher sees. mappo-tuned's network cloned
# on planner-filter's demonstrations, observing the window of its own filtered belief beside the
# paper's channels and the clock (the teacher's staleness weight grows with it), an 11x11 window;
# no RL. 3 shipped seeds; on the ceiling seeds 0.729 / 0.945 against its teacher's 0.737 / 0.949
# (``results/ceiling/README.md``).
register("mappo-bc-planner", variant_of="mappo-bc-aco", defaults={"teacher": "planner-filter", "bc_episodes": 320},
         quick=True, overrides=FILTER_OBSERVATION,
         description="mappo-tuned's policy cloned on planner-filter's demonstrations, observing the filtered "
                     "belief and the clock, no RL (beyond the paper)")
# mappo-dagger-aco's DAgger on planner-filter: the learner acts, planner-filter labels its states,
# only the distillation moves the actor, from the 320-episode clone above (issue 35).
register("mappo-dagger-planner", variant_of="mappo-bc-planner", defaults={**DAGGER, "bc_episodes": 320},
         timesteps=100_000, cost=1.5, sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc-planner, then DAgger on planner-filter's actions in the learner's own states "
                     "(beyond the paper)")
# The team's decision order observed (``obs_order``): planner-filter's UAVs decide in index order, each
# yielding to the cells the earlier UAVs it is linked with have just claimed (taking those UAVs where
# they are now instead, the planner observes 0.726 instead of 0.737 on the ceiling seeds), and a
# parameter-shared student cannot tell those neighbours from the others in the paper's location map.
# The same clone and DAgger with that channel, on 640 demonstrations cloned for 16 epochs (issue 35).
# Three pilot runs: held-out agreement 0.80-0.81 (0.75-0.76 for mappo-dagger-planner), rates 0.729 /
# 0.947 on the ceiling seeds, level with mappo-dagger-planner; not shipped (results/ceiling/README.md).
ORDER_OBSERVATION = {**FILTER_OBSERVATION, "obs_order": True}
register("mappo-dagger-planner-order", variant_of="mappo-dagger-planner",
         defaults={"bc_episodes": 640, "bc_epochs": 16}, overrides=ORDER_OBSERVATION,
         description="mappo-dagger-planner observing the team's decision order: the cells of the lower-index "
                     "UAVs it is linked with (beyond the paper)")
# The claims themselves observed (``obs_claims``): the UAVs decide in index order, each reading the cells
# its earlier linked neighbours have just chosen, the within-step exchange planner-filter's UAVs make
# (the rollout decodes one UAV index at a time; the demonstrations hold the teacher's own claims).
# The vector envs decode in order too (the policy's forward; ``vec_env.fill_claims`` fills the kept
# observations), so DAgger and PPO run on this observation.
CLAIMS_OBSERVATION = {**FILTER_OBSERVATION, "obs_claims": True}
register("mappo-bc-planner-claims", variant_of="mappo-bc-planner", defaults={"bc_episodes": 640, "bc_epochs": 16},
         overrides=CLAIMS_OBSERVATION,
         description="mappo-bc-planner reading the cells its lower-index linked neighbours have just claimed, "
                     "the UAVs deciding in index order (beyond the paper)")
# Then DAgger: the learner's UAVs decide in index order and planner-filter labels each UAV's state given
# the moves the learner's earlier UAVs made (``Controller.predict_given``); only the distillation moves
# the actor. Three pilot runs (``results/ceiling/README.md``): 0.737 / 0.947, +0.003 / -0.001 against the
# shipped clones; not shipped.
register("mappo-dagger-planner-claims", variant_of="mappo-bc-planner-claims",
         defaults={**DAGGER, "bc_episodes": 640, "bc_epochs": 16}, timesteps=100_000, cost=2.0,
         sampler="tuning.samplers:sample_dagger_params",
         description="mappo-bc-planner-claims, then DAgger on planner-filter's answers to the learner's own "
                     "moves, the UAVs deciding in index order (beyond the paper)")
# Then PPO: mappo-dagger-kick-aco-clock's on the finite-horizon task (this observation has the clock): the
# exploration rate's own increments paid at w_explore 100, the distillation to planner-filter falling to
# a floor of 0.5. A pilot from DAgger's seed 0 (2x10^5 steps, also at w_explore 300 and 1000 and with the
# distillation held at 1; ``results/ceiling/README.md``) traded exploration for observation every time:
# about +0.007 / -0.007 against its start; not shipped.
register("mappo-dagger-kick-planner-claims", variant_of="mappo-dagger-planner-claims",
         defaults={**DAGGER_KICK, "bc_episodes": 640, "bc_epochs": 16},
         overrides={"exploration_reward": "coverage", "w_explore": 100.0}, timesteps=300_000, cost=4.0,
         sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-planner-claims, then PPO with a distillation floor on the finite-horizon task "
                     "(beyond the paper)")
# Then the fitted-critic step (its branched worlds decode in index order too).
register("mappo-fpi-planner-claims", variant_of="mappo-bc-planner-claims", defaults={"improve_episodes": 400},
         cost=5.0,
         description="mappo-bc-planner-claims, then one soft policy-iteration step on a critic fitted on "
                     "branched worlds (beyond the paper)")
# The same three with the coarse summary beyond the window (``obs_summary``: block means of the UAV's
# whole filtered belief and E / t), which the policy and the fitted critic (a copy of its extractor)
# read: on the paper's maps a critic reading it tripled the fitted-critic step's exploration gain
# (README, "A critic of each UAV's own action"). Pilots without the points' demonstrations
# (``results/ceiling/README.md``): imitation does not use it (two DAgger seeds, 0.737 / 0.946); the
# fitted-critic step then buys +0.005 exploration at both (0.734 / 0.951 against planner-filter's 0.737 /
# 0.949); PPO at w_explore 100 trades observation for exploration (-0.006 / +0.005), the other way round
# from PPO without the summary. As registered (three seeds): DAgger 0.739 / 0.946, then the fitted-critic
# step 0.737 / 0.951, level with planner-filter. DAgger's three seeds are shipped; the improved ones are
# not (5.7 MB each: the merged policy of twice the width).
# Registered with the demonstrations of Fig. 7's twelve points too (``bc_point_episodes`` 20 beside the
# 640 of the training scenario, as the mixed-clone pilot) and, for the fitted-critic step, the pilots'
# 80 labelled episodes: the configuration of the three seeds in ``results/ceiling/pilots/mixed-summary/``.
# The pilots in ``pilots/summary/`` ran without the points' demonstrations (their params files say so).
SUMMARY_OBSERVATION = {**CLAIMS_OBSERVATION, "obs_summary": True}
register("mappo-dagger-planner-claims-summary", variant_of="mappo-dagger-planner-claims",
         defaults={"bc_point_episodes": 20}, overrides=SUMMARY_OBSERVATION,
         description="mappo-dagger-planner-claims also reading the coarse summary of its filtered belief and "
                     "search status beyond the window, cloned on demonstrations of Fig. 7's points too "
                     "(beyond the paper)")
register("mappo-dagger-kick-planner-claims-summary", variant_of="mappo-dagger-kick-planner-claims",
         overrides=SUMMARY_OBSERVATION,
         description="mappo-dagger-kick-planner-claims also reading the coarse summary beyond the window "
                     "(beyond the paper)")
register("mappo-fpi-planner-claims-summary", variant_of="mappo-dagger-planner-claims-summary",
         defaults={"improve_episodes": 80}, cost=5.0,
         description="mappo-dagger-planner-claims-summary, then one soft policy-iteration step on a critic "
                     "fitted on branched worlds, reading the summary too (beyond the paper)")
# Then the fitted-critic step; a one-seed pilot of 80 labelled episodes: +0.005 exploration for -0.005
# observation against its start; not shipped.
register("mappo-fpi-planner-order", variant_of="mappo-dagger-planner-order", defaults={"improve_episodes": 400},
         cost=5.0,
         description="mappo-dagger-planner-order, then one soft policy-iteration step on a critic fitted on "
                     "branched worlds (beyond the paper)")
# mappo-dagger-planner, then mappo-fpi-aco's soft policy-iteration step on a critic fitted on branched
# worlds (uav_marl.learn.improve), with mappo-fpi-aco's settings.
register("mappo-fpi-planner", variant_of="mappo-dagger-planner", defaults={"improve_episodes": 400}, cost=5.0,
         description="mappo-dagger-planner, then one soft policy-iteration step on a critic fitted on branched "
                     "worlds (beyond the paper)")


# mappo-dagger-planner, then mappo-dagger-kick-aco's PPO: from the DAgger run, PPO with the distillation
# to planner-filter falling to a floor of 0.5, on the reward paying exploration ten times (issue 35:
# RL on the filtered belief). A pilot from DAgger's seed 0 (2x10^5 steps, ``results/ceiling/README.md``)
# traded exploration for observation: +0.002 / -0.010 against its start; not shipped.
# RL only on that observation: mappo-tuned (its reward, its PPO settings, 4x10^5 steps as it was
# trained) observing the filtered belief, no teacher (issue 35's "RL only" row). Two pilot runs
# (``results/ceiling/README.md``): 0.625 / 0.676 on the ceiling seeds; not shipped.
register("mappo-filter", variant_of="mappo-tuned", overrides=FILTER_OBSERVATION, timesteps=400_000, cost=4.0,
         description="mappo-tuned observing the filtered belief and the clock, RL only (beyond the paper)")
register("mappo-dagger-kick-planner", variant_of="mappo-dagger-planner",
         defaults={**DAGGER_KICK, "bc_episodes": 320}, overrides={"w_explore": 10.0}, timesteps=300_000, cost=4.0,
         sampler="tuning.samplers:sample_kick_params",
         description="mappo-dagger-planner, then PPO with a distillation floor to planner-filter on a reward "
                     "paying exploration ten times (beyond the paper)")
