# CADRL: a pairwise MLP, value = min over entities.
name: cadrl
entity_type: false
cadrl_hidden: [150, 100, 100]
init_from: null
