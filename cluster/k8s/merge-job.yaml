# The merge step of a pouch-mc Indexed Job (study-job.yaml): joins /results/shard-0 … shard-(N-1)
# into /results/all, once `kubectl wait --for=condition=complete job/pouch-mc-study` returns.
# SHARDS must equal the study job's. A merge that is run again writes the same result.
apiVersion: batch/v1
kind: Job
metadata:
  name: pouch-mc-merge
spec:
  completions: 1
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: ghcr.io/example/pouch:latest
          env:
            - name: SHARDS
              value: "4"
          command:
            - sh
            - -c
            - >-
              set -- ; k=0; while [ "$k" -lt "$SHARDS" ]; do set -- "$@" "/results/shard-$k"; k=$((k+1)); done;
              exec pouch-mc merge "$@" --out /results/all --force
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: pouch-results
