import torch

from dexgrasp_system.data.loader import GraspDataset
from dexgrasp_system.grasp.rotations import rot6d_to_matrix

ds = GraspDataset(sets=("train",), protocol="strict", sources=("synthesised", "jittered"))
for n in ["train_box_0001", "train_bottle_0001", "train_sphere_0001", "train_mug_0002"]:
    o = ds.object_grasps(n)
    g = torch.tensor(o.grasps_M[o.labels], dtype=torch.float64)
    src = o.source[o.labels]
    par = o.parent[o.labels]
    R = rot6d_to_matrix(g[:, 3:9], check=False)
    dp = torch.cdist(g[:, :3], g[:, :3]) * 100
    c = ((torch.einsum("aij,bij->ab", R, R)) - 1) / 2
    ang = torch.rad2deg(torch.arccos(c.clamp(-1, 1)))
    d = dp + ang / 10
    d.fill_diagonal_(1e9)
    j = d.argmin(1)
    i = torch.arange(len(g))
    print(
        n,
        len(g),
        "synth",
        int((src == 0).sum()),
        f"LOO nearest: dp {dp[i, j].median():.2f} cm ang {ang[i, j].median():.1f} deg",
        "| among synth only:",
        end=" ",
    )
    s = torch.tensor(src == 0)
    if s.sum() > 1:
        ds_ = d[s][:, s]
        jj = ds_.argmin(1)
        ii = torch.arange(int(s.sum()))
        print(f"dp {dp[s][:, s][ii, jj].median():.2f} ang {ang[s][:, s][ii, jj].median():.1f}")
    else:
        print()
