# Grade a class as N shards on Kubernetes: an Indexed Job runs N pods, pod K grading shard K+1/N.
# The submissions and gradebooks live on a shared volume (a PVC named labkit-grading); when all
# pods are done, join the shards: labkit grade merge /grading/out/shard-*.csv --csv all.csv
# Every pod must use the same --seed so that each submission gets the seed of a single run.
apiVersion: batch/v1
kind: Job
metadata:
  name: labkit-grade
spec:
  completionMode: Indexed
  completions: 4
  parallelism: 4
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: grader
          # An image with Python, bubblewrap and labkit installed (e.g. the course's hub image).
          image: labkit-grader:latest
          # The grader runs as root in the pod and drops each kernel to a user of its own.
          securityContext:
            runAsUser: 0
          env:
            - name: SHARDS
              value: "4"
            - name: SEED
              value: "20261222"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              labkit grade /grading/submissions --seed "$SEED"
              --shard "$((JOB_COMPLETION_INDEX + 1))/$SHARDS"
              --csv "/grading/out/shard-$((JOB_COMPLETION_INDEX + 1)).csv"
          resources:
            requests: {cpu: "4", memory: 8Gi}
          volumeMounts:
            - {name: grading, mountPath: /grading}
      volumes:
        - name: grading
          persistentVolumeClaim: {claimName: labkit-grading}
