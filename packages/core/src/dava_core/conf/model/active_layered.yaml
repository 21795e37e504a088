# Active query x layered predictor (paper Section III; DESIGN, "The models").
name: active_layered
query: active          # active: query from h_shared; passive: a learned query per head
predictor: layered      # layered: shared + modal LSTMs; single: one LSTM over all modalities
conv_filters: [30, 30]   # FCN1/FCN2; the third layer has q_dim x heads filters
kernel_size: 3
stride: 2
q_dim: 10
v_dim: 10
heads: 4
query_units: [300, 100, 60]   # then q_dim x heads
shared_units: 20
modal_units: 30
alpha_feat: 0.001
alpha_coord: 0.0001
alpha_joint: 0.9
