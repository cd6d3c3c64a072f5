#!/usr/bin/env python3
"""Writes fixtures/formats/: grasp records in the datasets' own layouts, for the three-finger
fixture hand, written the way their code writes them, and expected.json with what each holds.

- dexgraspnet_three_finger.npy: DexGraspNet's grasp_generation/scripts/generate_grasps.py
  (np.save of a list of dicts; qpos by joint name plus WRJT*/WRJR* from transforms3d's
  mat2euler(R, axes='sxyz'); scale, qpos_st and the energies as Python floats).
- dexgraspbench_three_finger.npy: DexGraspBench's src/task/convert_format.py (np.save of one
  dict; pregrasp/grasp/squeeze qpos float32 [x, y, z, qw, qx, qy, qz, joints...]; obj_pose
  float64; obj_scale a NumPy float64 scalar; obj_path a str).
- dexgraspbench_three_finger_protocol2.npy: the same, pickled with protocol 2.
- bodex_raw_three_finger.npy: BODex's raw output as convert_format.py reads it (np.save of a
  dict; robot_pose float32 (1, N, 3, 7 + n); scene_path a list of str).

expected.json gives, per file and grasp, the hand description frame's pose in the object frame
(position, quat_wxyz), the joints by name (f32-rounded where the file stores float32) and the
object scale. Needs numpy and transforms3d (PyPI). Run from the repository root:
`python3 scripts/write-dataset-records.py`.
"""

import json
import os
import pickle

import numpy as np
import transforms3d

OUT = "fixtures/formats"
JOINTS = [
    "finger_a_proximal_joint", "finger_a_medial_joint", "finger_a_distal_joint",
    "finger_b_scissor", "finger_b_proximal_joint", "finger_b_medial_joint",
    "finger_b_distal_joint", "finger_c_scissor", "finger_c_proximal_joint",
    "finger_c_medial_joint", "finger_c_distal_joint",
]
ROT_NAMES = ["WRJRx", "WRJRy", "WRJRz"]
TRANSLATION_NAMES = ["WRJTx", "WRJTy", "WRJTz"]


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return transforms3d.quaternions.quat2mat(q)


def pose_json(rotation, translation):
    q = transforms3d.quaternions.mat2quat(rotation)
    return {"position": [float(v) for v in translation], "quat_wxyz": [float(v) for v in q]}


def dexgraspnet(rng, expected):
    data_list, records = [], []
    for _ in range(5):
        scale = float(rng.choice([0.06, 0.08, 0.1, 0.12, 0.15]))
        joints = rng.uniform(-0.3, 1.2, size=len(JOINTS)).tolist()
        rot = random_rotation(rng)
        translation = rng.uniform(-0.15, 0.15, size=3).tolist()
        qpos = dict(zip(JOINTS, joints))
        euler = transforms3d.euler.mat2euler(rot, axes="sxyz")
        qpos.update(dict(zip(ROT_NAMES, euler)))
        qpos.update(dict(zip(TRANSLATION_NAMES, translation)))
        qpos_st = dict(qpos)
        energies = rng.uniform(0, 1, size=6).tolist()
        data_list.append(dict(
            scale=scale, qpos=qpos, qpos_st=qpos_st, energy=energies[0], E_fc=energies[1],
            E_dis=energies[2], E_pen=energies[3], E_spen=energies[4], E_joints=energies[5],
        ))
        # The rotation the file's Euler angles give back, as DexGraspNet's loaders read it.
        read_back = transforms3d.euler.euler2mat(*euler, axes="sxyz")
        records.append({
            "frame": pose_json(read_back, translation),
            "joints": dict(zip(JOINTS, joints)),
            "object_scale": scale,
            "energy_total": energies[0],
        })
    np.save(os.path.join(OUT, "dexgraspnet_three_finger.npy"), data_list, allow_pickle=True)
    expected["dexgraspnet_three_finger.npy"] = records


def hand_qpos(rng, rotation, translation):
    q = transforms3d.quaternions.mat2quat(rotation)
    joints = rng.uniform(-0.3, 1.2, size=len(JOINTS))
    return np.concatenate([translation, q, joints]).astype(np.float32)


def frame_and_joints(qpos, obj_pose):
    """The description frame in the object frame, from float32 qpos and the object's pose."""
    qpos = qpos.astype(np.float64)
    hand_r = transforms3d.quaternions.quat2mat(qpos[3:7] / np.linalg.norm(qpos[3:7]))
    obj_r = transforms3d.quaternions.quat2mat(obj_pose[3:7])
    rotation = obj_r.T @ hand_r
    translation = obj_r.T @ (qpos[:3] - obj_pose[:3])
    return pose_json(rotation, translation), dict(zip(JOINTS, qpos[7:].tolist()))


def dexgraspbench(rng, expected):
    rot, translation = random_rotation(rng), rng.uniform(-0.1, 0.1, size=3)
    obj_q = transforms3d.quaternions.mat2quat(random_rotation(rng))
    obj_pose = np.concatenate([rng.uniform(-0.05, 0.05, size=3), obj_q])
    stages = [hand_qpos(rng, rot, translation) for _ in range(3)]
    new_data = {}
    new_data["obj_scale"] = np.array([0.08, 0.08])[0]
    new_data["obj_pose"] = obj_pose
    new_data["obj_path"] = "assets/object/example_bottle"
    new_data["pregrasp_qpos"] = stages[0]
    new_data["grasp_qpos"] = stages[1]
    new_data["squeeze_qpos"] = stages[2]
    np.save(os.path.join(OUT, "dexgraspbench_three_finger.npy"), new_data)
    # The same record as older NumPy and Python 2 era tools pickle it (protocol 2: globals by
    # GLOBAL, bytes by _codecs.encode, memo by BINPUT).
    with open(os.path.join(OUT, "dexgraspbench_three_finger_protocol2.npy"), "wb") as f:
        array = np.array(new_data, dtype=object)
        np.lib.format.write_array_header_1_0(f, np.lib.format.header_data_from_array_1_0(array))
        pickle.dump(array, f, protocol=2)
    frame, joints = frame_and_joints(stages[1], obj_pose)
    expected["dexgraspbench_three_finger.npy"] = expected["dexgraspbench_three_finger_protocol2.npy"] = [{
        "frame": frame,
        "joints": joints,
        "pregrasp_joints": dict(zip(JOINTS, stages[0][7:].astype(np.float64).tolist())),
        "squeeze_joints": dict(zip(JOINTS, stages[2][7:].astype(np.float64).tolist())),
        "object_scale": 0.08,
    }]


def bodex_raw(rng, expected):
    grasps, records = [], []
    for _ in range(4):
        rot, translation = random_rotation(rng), rng.uniform(-0.1, 0.1, size=3)
        stages = [hand_qpos(rng, rot, translation) for _ in range(3)]
        grasps.append(np.stack(stages))
        frame, joints = frame_and_joints(stages[1], np.array([0, 0, 0, 1, 0, 0, 0.0]))
        records.append({"frame": frame, "joints": joints, "object_scale": 1.0})
    robot_pose = np.stack(grasps)[None].astype(np.float32)
    raw = {"robot_pose": robot_pose, "scene_path": ["src/curobo/content/assets/scene/x.npy"]}
    np.save(os.path.join(OUT, "bodex_raw_three_finger.npy"), raw)
    expected["bodex_raw_three_finger.npy"] = records


def main():
    os.makedirs(OUT, exist_ok=True)
    rng = np.random.default_rng(20261222)
    expected = {"joints": JOINTS, "numpy": np.__version__}
    dexgraspnet(rng, expected)
    dexgraspbench(rng, expected)
    bodex_raw(rng, expected)
    with open(os.path.join(OUT, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()
