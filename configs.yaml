# Configuration blocks. `train.py --configs defaults cpu` merges blocks left to right,
# then the `--variant` block, then `--key value` flags. Every key must exist in `defaults`;
# its type there is the type a flag is parsed as. Units: "env steps" count simulator
# frames (agent steps x action_repeat), as in Dreamer and the paper.

defaults:
  # Run
  task: dmc_walker_walk
  variant: gru
  seed: 0
  steps: 1000000            # env steps to collect in total
  device: auto              # auto | cpu | cuda | cuda:N
  precision: "32"           # 32 | bf16 (autocast for the networks; losses stay fp32) | auto:
                            # bf16 on a GPU with bf16 or a CPU with AVX-512 / AMX, else 32
  channels_last: true       # memory layout of the conv nets
  compile: false            # torch.compile the conv nets
  kernels: auto             # conv kernels: torch (plain layers) | cpu_fast (models/kernels.py) | auto: cpu_fast on CPU
  keep_freed_memory: true   # glibc malloc keeps freed memory: no page faults per update
  flush_denormal: true      # CPU: denormal floats count as zero (Adam's moments of units
                            # whose gradient is zero decay into them, and each op on one is
                            # many times slower); changes no result above 1e-38
  # Environment
  action_repeat: 2          # the training repeat: physics steps per agent step. Time is data:
                            # a step at repeat r lasts r x the task's control timestep (fixed
                            # per DMC task), so the cells get dt = r / action_repeat training
                            # intervals (1 at the training repeat: the path as before)
  train_repeats: ""         # repeats that episodes are collected at, in turn, e.g. "1,4"
                            # ("": action_repeat only); env steps count physics steps
  eval_repeat: 0            # the acting repeat of evaluation and of imagination (0: action_repeat)
  time_limit: 1000          # env steps per episode
  image_size: 64
  render_quality: paper     # paper: MuJoCo defaults | fast: no shadows, no multisampling
  # Collection and schedule
  prefill: 5000             # random-policy env steps before training
  train_every: 1000         # env steps between training phases
  train_steps: 100          # updates per training phase
  pretrain: 100             # updates right after the prefill
  expl_noise: 0.3           # std of the additive Gaussian exploration noise
  eval_every: 5000          # env steps between evaluations (paper protocol)
  eval_episodes: 10         # episodes per evaluation
  eval_action: sample_mode  # sample_mode: DreamerV1's (best of N draws by density) | tanh_mean
  eval_mode_samples: 100    # draws per action for sample_mode
  log_every: 1000           # env steps between scalar logs
  video_every: 50000        # env steps between open-loop and eval videos (0: never)
  checkpoint_every: 10000   # env steps between checkpoints (and always at the end)
  keep_checkpoints: false   # pixel runs, true: each checkpoint also stays as
                            # checkpoints/<env step>.pt (a hard link; frozen_replay --at)
  # Replay
  batch_size: 50
  batch_length: 50
  replay_ram_steps: 500000  # agent steps kept in RAM; older episodes stay on disk only
  # World model (DreamerV1)
  cnn_depth: 32
  deter: 200
  stoch: 30
  hidden: 200
  units: 400
  min_std: 0.1
  reward_layers: 2
  free_nats: 3.0
  kl_scale: 1.0
  cell: gru                 # gru | gru_dt | ode: the RSSM's deterministic path
  # Neural-ODE cell (cell: ode)
  ode_field: mlp            # mlp | hamiltonian
  ode_method: rk4           # a torchdiffeq method: euler, midpoint, rk4, dopri5, ... (`--help`)
  ode_steps: 1              # fixed-step methods: steps per interval
  ode_rtol: 0.001           # adaptive methods
  ode_atol: 0.0001
  ode_tau: 1.0              # the one time constant: the ODE's integration time of one step
                            # at the training repeat (a step of dt intervals: tau x dt)
  ode_adjoint: false        # odeint_adjoint: O(1) memory, slower
  ode_backend: native       # native: own dopri5 / fixed-step loops (odeint's steps, fewer ops) | torchdiffeq: odeint always
                            # | torchode: torchode's dopri5, a step size per sample
  ode_reg_kinetic: 0.0      # RNODE's penalties, integrated with the state (training only): weight
  ode_reg_jacobian: 0.0     #   of the integral of |f|^2, and of |df/dh|_F^2 (Hutchinson, 1 probe)
  ode_hidden: 200
  ode_layers: 2
  ode_act: elu              # elu | tanh | softplus (hamiltonian: tanh | softplus)
  ode_init: glorot_small    # glorot_small: last layer x0.01 | orthogonal: as the NODA authors
  ode_initial: state        # what evolves: state, u(0) = h | input, u(0) = h + Linear(x)
  ode_dof: 0                # K degrees of freedom: the ODE state is 2K = (q, p); 0: the pixel
                            # cell keeps deter, the state simulator takes the task's K (envs/gym.py)
  ode_damping: false        # hamiltonian: learned non-negative damping
  # Behaviour (actor-critic in imagination)
  objective: dreamer        # dreamer | bird
  horizon: 15
  gamma: 0.99
  lambda_: 0.95
  value_layers: 3
  actor_layers: 4
  actor_init_std: 5.0
  actor_min_std: 0.0001
  actor_mean_scale: 5.0
  actor_entropy: 0.0        # objective dreamer: + alpha H(pi) at the posterior states in the
                            # actor's objective (DreamerV1: none; an option, as DreamerV2 has)
  value_target_every: 0     # 0: lambda-returns bootstrap on the value net (DreamerV1); N: on a
                            # copy refreshed every N updates (DreamerV2's slow critic: 100)
  # BIRD (objective: bird)
  bird_reweight_clip: 1.0
  bird_ent_alpha: 1.0e-8
  bird_buffer_episodes: 100 # train on the newest N episodes only
  # Optimisation
  model_lr: 6.0e-4
  value_lr: 8.0e-5
  actor_lr: 8.0e-5
  actor_lr_drop_at: 0       # env step from which the actor's rate is actor_lr x actor_lr_drop
                            # (0: never, as in DreamerV1; a test against late falls)
  actor_lr_drop: 0.1        # in (0, 1]
  adam_eps: 1.0e-7
  grad_clip: 100.0
  max_nonfinite: 10         # consecutive skipped (non-finite) updates before the run stops
  # ---- State-based agents (variants sac, td3, ae_sac, noda_sac on gym_* tasks) ----------
  # Spinning Up's SAC / TD3 defaults, which the paper used ("Experimental Details"). Shared
  # with the pixel side: task, seed, steps, device, gamma, log_every, checkpoint_every,
  # max_nonfinite. The `mf_*` sizes live here (not in the variant blocks) so that the
  # `debug` preset shrinks them.
  mf_hidden: 256            # actor and critics: mf_layers hidden layers of this width (ReLU)
  mf_layers: 2
  mf_lr: 0.001              # Adam, actor and critics (spinning up's pi_lr = q_lr)
  mf_batch_size: 100        # sac, td3 (spinning up; the paper keeps it)
  model_batch_size: 256     # ae_sac, noda_sac: SAC's and the model's batch (paper: B1 = B2 = 256)
  mf_replay_size: 1000000   # real transitions kept (FIFO)
  mf_start_steps: 10000     # uniform random actions before the policy acts
  mf_update_after: 1000     # env steps before the first update
  mf_update_every: 50       # env steps between update phases; a phase runs as many updates
  mf_updates_per_step: 1    #   as env steps passed times this (SAC updates per env step)
  sim_updates_per_step: 1   # the same for the model-based variants' schedules (MBPO: 20)
  mf_polyak: 0.995          # target networks: theta' <- polyak theta' + (1 - polyak) theta
  mf_max_ep_len: 1000       # env steps per episode (Pendulum-v1 keeps its 200)
  mf_eval_every: 4000       # env steps between evaluations (the paper's figure)
  mf_eval_episodes: 10      # deterministic policy (SAC: tanh of the mean)
  mf_threads: 1             # torch intra-op threads per run (the updates are overhead-bound)
  sac_alpha: 0.2            # fixed entropy coefficient (spinning up; the paper)
  sac_autotune: false       # option: learn alpha towards entropy -|A| (SB3's default)
  td3_act_noise: 0.1        # exploration noise std
  td3_target_noise: 0.2     # target policy smoothing std
  td3_noise_clip: 0.5
  td3_policy_delay: 2
  td3_noise_units: env      # env: the noise stds in the task's action units (Spinning Up's) |
                            # normalized: in [-1, 1] action units
  # NODA-SAC / AE-SAC (Algorithms NODA-SAC, G, T2 of the paper's appendix). The simulator
  # also reads ode_dof (latent 2K), ode_field, ode_method, ode_rtol, ode_atol, ode_tau,
  # ode_steps, ode_adjoint, ode_damping, ode_layers, ode_act, ode_init (its width is
  # sim_ode_hidden; ode_initial is the pixel RSSM's and must stay `state`); the variant
  # blocks set the solver keys.
  sim_transition: ode       # ode: NODA | mlp: AE (u' = MLP([u, a]))
  sim_hidden: 128           # encoder / decoder / reward width (authors' simulator_hidden_dim)
  sim_layers: 3             # encoder / decoder hidden layers (authors: 1 + 2 residual)
  sim_ode_hidden: 128       # the field's width (authors: = simulator_hidden_dim); the state
                            # side's ode_hidden, so that ode_hidden stays the pixel side's
  sim_mu: 0.5               # T2: mu (recon + pred) + (1 - mu) reward (paper: 0.5 / 0.5)
  sim_lr: 0.001             # Adam (authors' simulator_lr; the paper's Ant study)
  sim_weight_decay: 0.0     # paper: none given; authors' NODA.py: 1e-5 (an option)
  sim_every: 50             # N2: env steps between imagined generations (paper: not given;
                            #     one per update phase, as spinning up's 50-step cycle)
  sim_rollout: 10           # N3: model steps per generation (the paper gives none; the authors'
                            #   `imagine_step = 10` on latent_planner is never used: their rollouts
                            #   run 1200 / 200 / 50 steps from env.reset() on their branches)
  sim_updates: 1            # SAC updates on imagined batches per generation (Algorithm 1: 1)
  sim_buffer_size: 1000000  # D_m, imagined transitions kept (authors: = the replay size)
  sim_checkpoint_imagined: false  # true: checkpoints hold D_m too, so a resume is exact (Hopper
                            #   at 1e6: ~110 MB more per checkpoint); false: D_m is rebuilt
  sim_real_updates: true    # false: SAC trains on imagined batches only (authors' SSAC.py)
  sim_schedule: paper       # how SAC's batches mix real and imagined data (dreamer/state/schedule.py):
                            # paper | mixed | branched
  sim_imagined_ratio: 0.95  # branched: the imagined share of each SAC batch (MBPO: 0.95)
  sim_branches: 0           # branched: rollouts per generation (0: model_batch_size)
  sim_rollout_schedule: ""  # branched: "a,b,lo,hi" rollout length lo up to env step a, hi from b
                            #   on, linear between (MBPO's Hopper: 20k-100k, 1 -> 15); "": sim_rollout

# Smaller networks and batches: `make train` (25k env steps) in about 25 min at fp32 on 2 cores.
cpu:
  task: dmc_walker_walk
  steps: 25000
  precision: auto           # bf16 where the CPU has fast bf16 (AVX-512 / AMX), else fp32
  render_quality: fast
  prefill: 5000
  train_every: 1000
  train_steps: 100
  pretrain: 100
  eval_every: 5000
  eval_episodes: 2
  video_every: 10000
  checkpoint_every: 5000
  batch_size: 16
  batch_length: 32
  cnn_depth: 16
  deter: 100
  stoch: 20
  hidden: 100
  units: 200
  ode_hidden: 100

# Tiny: for tests and smoke runs (seconds, learns nothing).
debug:
  task: dmc_cartpole_balance
  steps: 400
  precision: "32"
  render_quality: fast
  time_limit: 200
  prefill: 200
  train_every: 100
  train_steps: 2
  pretrain: 2
  eval_every: 200
  eval_episodes: 1
  log_every: 100
  video_every: 200
  checkpoint_every: 200
  batch_size: 4
  batch_length: 10
  replay_ram_steps: 10000
  cnn_depth: 4
  deter: 16
  stoch: 4
  hidden: 16
  units: 16
  horizon: 5
  ode_hidden: 16
  bird_buffer_episodes: 4
  # state-based agents (gym_* tasks)
  mf_hidden: 16
  mf_batch_size: 8
  model_batch_size: 8
  mf_replay_size: 10000
  mf_start_steps: 100
  mf_update_after: 50
  mf_update_every: 25
  mf_max_ep_len: 100
  mf_eval_every: 200
  mf_eval_episodes: 1
  sim_hidden: 16
  sim_ode_hidden: 16
  sim_every: 50
  sim_rollout: 2
  sim_buffer_size: 1000

# NODA as its authors published it (NODA_tianshou `NODA.py`): tanh field with orthogonal
# init, dopri5 at rtol = atol = 1e-7 over tau = 0.1. Use with `--variant ode`
# (or ode_hamiltonian / ode_bird): `--configs defaults noda_authors --variant ode`.
noda_authors:
  ode_act: tanh
  ode_init: orthogonal
  ode_method: dopri5
  ode_rtol: 1.0e-7
  ode_atol: 1.0e-7
  ode_tau: 0.1
  ode_layers: 2

# Variants (`--variant NAME`): each sets the one component it changes.
gru:
  cell: gru
  objective: dreamer
gru_dt:                     # the GRU told each step's interval: the baseline for time as data
  cell: gru_dt
  objective: dreamer
ode:
  cell: ode
  ode_field: mlp
  objective: dreamer
ode_hamiltonian:
  cell: ode
  ode_field: hamiltonian
  ode_act: tanh             # dH/du needs curvature (ELU's is zero for positive inputs)
  objective: dreamer
bird:
  cell: gru
  objective: bird
ode_bird:
  cell: ode
  ode_field: mlp
  objective: bird
dreamer_window:             # Dreamer on BIRD's replay window: BIRD with weights 1, alpha 0
  cell: gru
  objective: bird
  bird_reweight_clip: 0.0
  bird_ent_alpha: 0.0

# State-based variants (gym_* tasks; `python train.py --task gym_hopper --variant sac`).
# Sizes and schedule are the `mf_*` / `sim_*` keys of `defaults` (shrunk by `debug`).
# Each block's task (gym_hopper) is the variant's default task, as it is merged after
# the presets; `--task` picks another.
sac:
  task: gym_hopper
  action_repeat: 1
td3:
  task: gym_hopper
  action_repeat: 1
sac_b256:                   # control: SAC at the batch the model-based variants train with
  task: gym_hopper
  action_repeat: 1
  mf_batch_size: 256
sac_utd:                    # control: SAC at the `branched` block's updates per env step, batch
  task: gym_hopper          #   256, no model (more updates alone)
  action_repeat: 1
  mf_batch_size: 256
  mf_updates_per_step: 2
ae_sac:                     # AE: NODA's ODE replaced by an MLP of the same size
  task: gym_hopper
  action_repeat: 1
  sim_transition: mlp
  ode_act: tanh
  ode_init: orthogonal
  ode_layers: 2
noda_sac:                   # NODA: the authors' field and solver (NODA_tianshou NODA.py)
  task: gym_hopper
  action_repeat: 1
  sim_transition: ode
  ode_field: mlp            # --ode_field hamiltonian: the Hamiltonian field
  ode_act: tanh
  ode_init: orthogonal
  ode_method: dopri5
  ode_rtol: 1.0e-7
  ode_atol: 1.0e-7
  ode_tau: 0.1
  ode_layers: 2
noda_sac_rk4:               # NODA-SAC, the solver loosened: trained simulators on Hopper,
  task: gym_hopper          #   HalfCheetah and Ant predict held-out transitions as well with two rk4
  action_repeat: 1          #   steps (8 NFE) as with dopri5 1e-7 (20-50 NFE), within 0.3 %
  sim_transition: ode       #   (docs/results/ode_tolerance.md)
  ode_field: mlp
  ode_act: tanh
  ode_init: orthogonal
  ode_method: rk4
  ode_steps: 2
  ode_tau: 0.1
  ode_layers: 2

# NODA-SAC's schedules (dreamer/state/schedule.py), for ae_sac and noda_sac alike, so that the
# ODE is the only difference: `--configs defaults <schedule> --variant noda_sac`.
paper:                      # the reproduction: the paper's Algorithm 1 with the authors' latent
  sim_schedule: paper
  sim_every: 50
  sim_updates: 1
  sim_rollout: 10
  ode_dof: 4                # latent 2K = 8 (the authors' simulator_latent_dim, every task)
mixed:                      # one real and one imagined batch per update (the authors' later branches)
  sim_schedule: mixed
  sim_every: 50
  sim_rollout: 10
branched:                   # MBPO's design at this CPU's budget (docs/results/mujoco_100k.md)
  sim_schedule: branched
  sim_every: 250            # MBPO: model and rollouts every 250 env steps
  sim_branches: 5000        # MBPO: 100,000 rollouts per 250 steps; here 20 per env step
  sim_rollout: 1
  sim_rollout_schedule: "20000,150000,1,15"   # MBPO's Hopper code: 1 -> 15 from 20k to 150k
  sim_imagined_ratio: 0.95  # MBPO: 95 % of SAC's batch imagined
  sim_updates_per_step: 2   # MBPO: 20; here 2 (the sac_utd control matches it)
  sim_buffer_size: 200000   # MBPO's Hopper keeps one epoch (4 generations) of rollouts
