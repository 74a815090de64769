# raftsweep workers: one run each (`--concurrency 1`, one solver thread), pulling runs
# from the server over HTTP with the worker token from the Secret `raftsweep-tokens`.
# Requests match a run's measured peak memory: a level-5 run with flow (`nsch`) peaks
# at 2.8 GB, without flow (`ch`) at 0.18 GB; level 4 at 0.67 / 0.05 GB
# (docs/performance.md). Scale by hand (`kubectl scale deployment/raftsweep-worker
# --replicas=N`) or on the queue (keda.yaml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: raftsweep-worker
  labels: {app: raftsweep, component: worker}
spec:
  replicas: 2
  selector:
    matchLabels: {app: raftsweep, component: worker}
  template:
    metadata:
      labels: {app: raftsweep, component: worker}
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001}
      containers:
        - name: worker
          image: raftsweep:latest
          command:
            - raftsweep-worker
            - --server
            - http://raftsweep-server:8080
            - --token-file
            - /secrets/worker_token
            - --concurrency
            - "1"
            - --solver-threads
            - "1"
            - --checkpoint-every-s
            - "300"
          resources:
            requests: {cpu: "1", memory: 3Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: tokens, mountPath: /secrets, readOnly: true}
      # On SIGTERM (scale-down, drain, rollout) a worker stops its run between time
      # steps, uploads a checkpoint and releases the run; the next worker resumes it.
      # That takes a time step and an upload (seconds at level 5); 60 s leaves margin.
      terminationGracePeriodSeconds: 60
      volumes:
        - name: tokens
          secret:
            secretName: raftsweep-tokens
            defaultMode: 0400
