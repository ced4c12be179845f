# The soft hand with 16 cm fingers, for thicker waists and handles than the default's 5 cm
# fingers serve (sections up to about 2.8 cm across). Fingers of length L that curl from one
# mount close their tips round a section up to about 2 (L / pi - finger_radius - cage_clearance)
# across: 8.6 cm here. Everything not named here keeps its default (config/params.yaml).
# Use: rope-caging plan MESH --config config/soft_long_fingers.yaml
rope_caging_node:
  ros__parameters:
    gripper:
      model: soft
      soft:
        finger_length: 0.16
