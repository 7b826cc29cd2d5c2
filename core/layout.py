"""Where each quantity lives inside the 262-d per-person feature vector (reference §1.4)."""

NUM_JOINTS = 22
FEATURE_DIM = 262

POSITIONS = slice(0, 66)  # 22 global joint positions, metres, canonical frame
VELOCITIES = slice(66, 132)  # p(t+1) - p(t), metres per frame
ROTATIONS = slice(132, 258)  # local 6D rotations of joints 1..21
CONTACTS = slice(258, 262)  # left ankle, left toe, right ankle, right toe

FPS = 30
MIN_CLIP_FRAMES = 15  # raw frames of the shortest clip the dataset keeps
MAX_FRAMES = 300  # raw frames of one training crop; 299 feature frames after velocities
