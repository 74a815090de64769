# Scale the workers on the queue with KEDA (keda.sh) reading the server's /metrics
# through Prometheus: one worker per claimable or running run, none when idle.
# Needs KEDA and a Prometheus that scrapes the server (the pod carries the usual
# prometheus.io annotations; /metrics takes the `read` token once tokens exist).
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: raftsweep-worker
spec:
  scaleTargetRef:
    name: raftsweep-worker
  minReplicaCount: 0
  maxReplicaCount: 32
  # Scale down slowly: a worker told to stop releases its run, which then waits for
  # another worker.
  cooldownPeriod: 600
  triggers:
    - type: prometheus
      metadata:
        serverAddress: http://prometheus-server.monitoring:9090
        query: sum(raftsweep_runs{state=~"queued|running|retry_wait"})
        threshold: "1"
