# The all-scenario data of all8.sh and dagger.sh (the v3 recipe's, highway-dense relabelled by
# the rule-where-safe teacher); sourced by both, so a DAgger resume sees the data its BC run saw.
DATA="data.path=[data/all8_teacher_g100,data/all8_teacher_g100_s2000,data/eb_v2_s0,data/eb_v2_s2000,data/intersection_v2_s0,data/intersection_v2_s2000,data/exit_v2_s0,data/exit_v2_s2000,data/hd_rws_s0,data/hd_rws_s2000]"
