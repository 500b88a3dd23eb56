# A pouch-mc study as a Kubernetes Indexed Job: pod K (JOB_COMPLETION_INDEX) runs shard K of
# SHARDS into /results/shard-K, with --resume, so a pod that is evicted or preempted and
# started again continues from its last checkpoint chunk. Kubernetes sends SIGTERM and waits
# terminationGracePeriodSeconds before SIGKILL: pouch-mc checkpoints what finished on SIGTERM.
# Keep spec.completions, spec.parallelism (at most) and SHARDS equal. See README.md, "Clusters".
#
#   kubectl create configmap pouch-study --from-file=study.toml=studies/rig_noise.toml
#   kubectl apply -f cluster/k8s/results-pvc.yaml -f cluster/k8s/study-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/pouch-mc-study
#   kubectl apply -f cluster/k8s/merge-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: pouch-mc-study
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimitPerIndex: 3
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      terminationGracePeriodSeconds: 60
      containers:
        - name: shard
          image: ghcr.io/example/pouch:latest
          env:
            - name: SAMPLES
              value: "10000"
            - name: SHARDS
              value: "4"
          command:
            - sh
            - -c
            - >-
              exec pouch-mc run /study/study.toml --samples "$SAMPLES"
              --shard "$JOB_COMPLETION_INDEX/$SHARDS" --out "/results/shard-$JOB_COMPLETION_INDEX"
              --threads 1 --resume --quiet
          resources:
            requests:
              cpu: "1"
              memory: 256Mi
          volumeMounts:
            - name: study
              mountPath: /study
              readOnly: true
            - name: results
              mountPath: /results
      volumes:
        - name: study
          configMap:
            name: pouch-study
        - name: results
          persistentVolumeClaim:
            claimName: pouch-results
