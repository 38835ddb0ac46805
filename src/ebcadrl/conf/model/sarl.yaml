# SARL-style value network (paper §3.2); entity_type adds the 4-way one-hot (EB-CADRL).
name: sarl
entity_type: true
mlp1: [300, 200]
mlp2: [200, 100]
attention: [200, 200]
mlp3: [300, 200, 200]
with_global_state: true
init_from: null
