"""The 21-joint hand skeleton (MANO / MediaPipe order), used by handpose, the learner and the synthetic world.

Joint i: 0 wrist; thumb 1 CMC, 2 MCP, 3 IP, 4 tip; index 5 MCP, 6 PIP, 7 DIP, 8 tip; middle 9-12; ring 13-16;
little 17-20 (MCP, PIP, DIP, tip). Arrays of a hand are (…, 21, 3) metres in that order.
"""
from __future__ import annotations

N_JOINTS = 21
JOINT_NAMES = ("wrist",
               "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
               "index_mcp", "index_pip", "index_dip", "index_tip",
               "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
               "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
               "little_mcp", "little_pip", "little_dip", "little_tip")
WRIST = 0
#: the middle finger's MCP ("joint 9"): the hand's reference point (grasp detection, hand frames)
MIDDLE_MCP = 9
#: parent of each joint in the kinematic tree (-1: the wrist is the root)
PARENT = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19)
#: the five chains from the wrist to each fingertip (for drawing)
CHAINS = ((0, 1, 2, 3, 4), (0, 5, 6, 7, 8), (0, 9, 10, 11, 12), (0, 13, 14, 15, 16), (0, 17, 18, 19, 20))
#: joints of the palm, and the four finger knuckles (MCPs)
PALM = (0, 1, 5, 9, 13, 17)
KNUCKLES = (5, 9, 13, 17)
TIPS = (4, 8, 12, 16, 20)
HANDS = ("left_hand", "right_hand")

assert len(JOINT_NAMES) == len(PARENT) == N_JOINTS and JOINT_NAMES[MIDDLE_MCP] == "middle_mcp"
