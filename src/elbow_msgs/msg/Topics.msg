# Default topic names of the elbow graph, one place for every node, tool and test.
# (This message is never published; it only carries the constants.)
string PISTON_LENGTHS = "piston_lengths"          # elbow_msgs/PistonLengths, plant -> fk
string MEASURED_ANGLES = "elbow_angles"           # elbow_msgs/ElbowAngles, fk -> controller
string REFERENCE_ANGLES = "reference_angles"      # elbow_msgs/ElbowAngles, reference -> controller
string DUTY_CYCLES = "duty_cycles"                # elbow_msgs/DutyCycles, controller -> plant
string CONTROLLER_STATE = "controller_state"      # elbow_msgs/ControllerState, controller -> tools
string JOINT_STATES = "joint_states"              # sensor_msgs/JointState, fk -> robot_state_publisher, viz
string MARKERS = "elbow_markers"                  # visualization_msgs/MarkerArray, elbow_visualizer -> RViz
