# @package _global_
# The all-scenario recipe with the project's teacher (envs.demonstrator TEACHER_KINDS: the search in
# highway-dense, exit, roundabout and intersection, the rule driver elsewhere), on 100 episodes per skill group.
#   python trainers/bc.py recipe=bc_all_scenarios_teacher run_dir=runs/all8t/expert-ads            # Expert-ADS
#   python trainers/bc.py recipe=bc_all_scenarios_teacher model=dense run_dir=runs/all8t/dense-ads # DenseADS
# Then part 2: python trainers/ppo_finetune.py recipe=ppo_all_scenarios init=RUN_DIR/checkpoints/best.pt ...
# More data helps (results/bc_more_data): collect a second set with the data.default settings below but
# --seed 2000 --out data/all8_teacher_g100_s2000 (expertad-collect), then train on
# "data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000]": 44-50 % collisions after DAgger, against 54-64 %.
# Sets collected before 2026-12-20 hold emergency-brake episodes of its old set speeds: BC refuses them;
# re-collect emergency-brake into its own folder and add data.drop_stale_scenarios=true
# (results/emergency_brake_speeds, "Commands"). Sets collected before 2026-12-21 hold highway-dense
# episodes of the 10 m search (now rule where safe): the same, e.g. expertad-collect --scenario
# highway-dense --episodes 33 --seed 0 --out data/hd_rws_s0 (results/hd_rule_where_safe_students).
data:
  path: null              # the dataset below, collected by the first run that needs it, then reused
  default:
    out: data/all8_teacher_g100
    scenarios: [highway, highway-dense, merge, roundabout, intersection, exit, two-way, emergency-brake]
    episodes: 100         # per skill group (5 groups: 500 episodes; overtake 34 + 33 + 33,
    per_group: true       # give_way 50 x 2, merge / navigation / emergency_brake 100 each)
    seed: 0               # episode i of a scenario uses seed i (test seeds are 1000..)
    workers: 2
    demonstrator: teacher
train:
  epochs: 20
  batch_size: 64
dagger:
  rounds: 4               # after the 20 BC epochs, in the same command
  episodes: 6             # learner roll-outs per scenario and round (seeds 50000 + 100000 r ..)
  epochs: 3               # epochs on the aggregate after each round
  max_steps: 40           # longer than every scenario's episode
  eval_episodes: 5        # closed-loop check per scenario after the BC epochs and each round (seeds 200000..)
  demonstrator: teacher   # who labels the learner's states (as the data)
num_threads: 1
logger:
  exp_name: bc_all_scenarios_teacher
