# Passive query x layered predictor (paper Section III; DESIGN, "The models").
# Keys = the fields of dava_core.models.model.ModelConfig and dava_core.models.loss.LossConfig (the dicts
# build_module takes as model= and loss=); null = the module's default.
name: passive_layered
query: passive          # active: query from h_shared; passive: a learned query per head
predictor: layered      # layered: shared + modal LSTMs; single: one LSTM over all modalities
heads: 4                      # N
q_dim: 10                     # = k_dim
v_dim: 10
fcn_hidden: [30, 30]          # FCN1/FCN2 filters; the last layer has q_dim x heads
kernel: 3
stride: 2
strides: []                   # one per FCN layer (3), replacing `stride`: [2, 2, 1] for 32x32 frames
query_hidden: [300, 100, 60]  # Active query MLP, then q_dim x heads
modal_hidden: 30
shared_hidden: 20
shared_input: previous        # eq. 5 as printed: h_modal^{t-1}
single_hidden: 50             # the single predictor's LSTM (not in the paper)
attention_temperature: 1.0    # softmax(K.Q / tau); the paper prints sqrt(HW) = 8 (docs/notebook/recipe-search.md)
attention_normalize: false    # true: cosine logits in [-1/tau, 1/tau], never one-hot (docs/notebook/recipe-search.md)
query_init_std: 1.0           # spread of the initial per-head queries (docs/notebook/recipe-search.md)
fcn_padding: zeros            # FCN1/FCN2 border padding: zeros | replicate (docs/notebook/recipe-search.md)
alpha_feat: 0.001
alpha_coord: 0.0001
alpha_joint: 0.9
