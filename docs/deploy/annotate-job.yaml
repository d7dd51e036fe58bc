# Grasp annotation of a dataset as a Kubernetes Indexed Job: 8 pods, each labelling every 8th
# object (`--shard auto/8` reads the pod's JOB_COMPLETION_INDEX). The dataset lives on a shared
# volume that every pod mounts; the shards write disjoint objects' label files, each under its
# own lock, so the merged result is the dataset's folder itself, the same files one machine
# writes. A pod that is killed or evicted is restarted and resumes from its objects'
# `grasps.partial.json` checkpoints.
#
# Before: generate the dataset onto the volume once (`nerfgrasp dataset shoes --out /data/shoes`)
# and build an image with the release `nerfgrasp` binary on its PATH (any Debian-based image:
# `cargo build --release`, then copy `$CARGO_TARGET_DIR/release/nerfgrasp`).
# Keep `completions`, `parallelism` and the `auto/N` of the command equal (a test checks it).
apiVersion: batch/v1
kind: Job
metadata:
  name: nerfgrasp-annotate
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: annotate
          image: nerfgrasp:latest
          command: ["nerfgrasp", "grasps", "annotate", "--dataset", "/data/shoes", "--shard", "auto/8"]
          resources:
            requests:
              cpu: "4"
              memory: 4Gi
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: nerfgrasp-data   # ReadWriteMany: every pod writes into the one dataset
