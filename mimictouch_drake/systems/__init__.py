"""The station's and the controller's other Drake LeafSystems, one per module (the sensors are in
`sensors/`, the policies in `policies/`).

  action_composer.py               ActionComposer: a = a_o + clip(a_r), the residual within limits
  pose_target_integrator.py        PoseTargetIntegrator: delta-pose actions -> desired pose X_WE
  differential_ik.py               MakeDifferentialIK: Drake's integrator, configured for the arm
  tactile_encoder.py               TactileEncoder: tactile image -> y_T
  audio_encoder.py                 AudioEncoder: audio window -> y_A
  end_effector_pose.py             EndEffectorPose: X_WE from the plant's body poses
  forward_kinematics_pose.py       ForwardKinematicsPose: X_WE from measured joints (hardware)
  gripper_driver.py                GripperDriver: force-limited finger position control
  payload_gravity_compensation.py  PayloadGravityCompensation: holds up the peg, as Franka does
  contact_force_on_body.py         ContactForceOnBody: the net contact force on one body
  sensor_logger.py                 SensorLogger: the pose, tactile and audio streams of a run
"""
