# CADRL: a pairwise MLP (widths: cadrl_hidden), value = min over entities.
name: cadrl
entity_type: false
