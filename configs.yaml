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
  precision: "32"           # 32 | bf16 (autocast for the networks; losses stay fp32)
  channels_last: true       # memory layout of the conv nets
  compile: false            # torch.compile the conv nets
  keep_freed_memory: true   # glibc malloc keeps freed memory: no page faults per update
  # Environment
  action_repeat: 2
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
  cell: gru                 # gru | ode: the RSSM's deterministic path
  # Neural-ODE cell (cell: ode)
  ode_field: mlp            # mlp | hamiltonian
  ode_method: rk4           # a torchdiffeq method: euler, midpoint, rk4, dopri5, ... (`--help`)
  ode_steps: 1              # fixed-step methods: steps per interval
  ode_rtol: 0.001           # adaptive methods
  ode_atol: 0.0001
  ode_tau: 1.0              # integration interval per RSSM step
  ode_adjoint: false        # odeint_adjoint: O(1) memory, slower
  ode_hidden: 200
  ode_layers: 2
  ode_act: elu              # elu | tanh | softplus (hamiltonian: tanh | softplus)
  ode_init: glorot_small    # glorot_small: last layer x0.01 | orthogonal: as the NODA authors
  ode_initial: state        # what evolves: state, u(0) = h | input, u(0) = h + Linear(x)
  ode_dof: 0                # K degrees of freedom: the ODE state is 2K = (q, p); 0 keeps deter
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
  # BIRD (objective: bird)
  bird_reweight_clip: 1.0
  bird_ent_alpha: 1.0e-8
  bird_buffer_episodes: 100 # train on the newest N episodes only
  # Optimisation
  model_lr: 6.0e-4
  value_lr: 8.0e-5
  actor_lr: 8.0e-5
  adam_eps: 1.0e-7
  grad_clip: 100.0
  max_nonfinite: 10         # consecutive skipped (non-finite) updates before the run stops

# Smaller networks and batches: trains in about 15 minutes on a 2-core laptop CPU.
cpu:
  task: dmc_walker_walk
  steps: 25000
  precision: bf16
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
