# A sharded `quadwheel eval EVAL` as a Kubernetes Indexed Job: pod I of `completions` runs
# `eval $EVAL $ARGS --shard I/N` (JOB_COMPLETION_INDEX is I; keep SHARDS equal to `completions`)
# and writes /results/shard-I.json on a shared volume. EVAL is recovery (as below), nav,
# nav-suite, tracking, terrain or localization; ARGS its arguments (e.g. EVAL=nav-suite,
# ARGS="--generate 200 --trials-per-world 5 --jobs 2"). The image holds the quadwheel binary, MuJoCo's library
# and the repository's policies/ and configs/, with the repository root as its working directory.
#
#   kubectl apply -f scripts/cluster/k8s-eval-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/qw-eval-merge
#   kubectl logs job/qw-eval-merge          # the table; merged.json is on the volume
#
# The merge step is the second Job: its init container waits until all SHARDS files are on the
# volume (so start from an empty volume: old shard files would start it early), then
# `quadwheel merge` checks they are one run and prints the unsharded run's table and JSON. If a
# shard fails for good the merge times out (activeDeadlineSeconds). Or run the merge by hand after
# `kubectl wait --for=condition=complete job/qw-eval`, anywhere the files are.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: qw-results
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: qw-eval
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 8 # retries over all shards (a retried shard recomputes the same records)
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: shard
          image: quadwheel:latest # your build of the repository
          env:
            - name: SHARDS
              value: "8" # = completions
            - name: EVAL
              value: "recovery"
            - name: ARGS
              value: "--terrain all --trials 25000 --threads 2"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              quadwheel eval $EVAL $ARGS
              --shard $JOB_COMPLETION_INDEX/$SHARDS --json
              > /results/shard-$JOB_COMPLETION_INDEX.json.tmp &&
              mv /results/shard-$JOB_COMPLETION_INDEX.json.tmp /results/shard-$JOB_COMPLETION_INDEX.json
          resources:
            requests:
              cpu: "2"
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: qw-results }
--- # merge: waits for the shards' files, then merges them
apiVersion: batch/v1
kind: Job
metadata:
  name: qw-eval-merge
spec:
  backoffLimit: 0
  activeDeadlineSeconds: 172800
  template:
    spec:
      restartPolicy: Never
      initContainers:
        - name: wait-for-shards
          image: busybox:1.36
          env:
            - { name: SHARDS, value: "8" } # = the shards' completions
          command: ["/bin/sh", "-c"]
          args:
            - >-
              until [ "$(ls /results/shard-*.json 2>/dev/null | wc -l)" -ge "$SHARDS" ];
              do sleep 30; done
          volumeMounts:
            - { name: results, mountPath: /results }
      containers:
        - name: merge
          image: quadwheel:latest
          command: ["/bin/sh", "-c"]
          args:
            - >-
              quadwheel merge --json /results/shard-*.json > /results/merged.json &&
              quadwheel merge /results/shard-*.json | tee /results/table.txt
          volumeMounts:
            - { name: results, mountPath: /results }
      volumes:
        - name: results
          persistentVolumeClaim: { claimName: qw-results }
