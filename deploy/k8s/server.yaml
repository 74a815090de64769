# The raftsweep server: one replica (SQLite has one writer, and the server is the only
# process that opens the database), its database on a PersistentVolumeClaim, tokens
# imported from the Secret `raftsweep-tokens` before it starts, and a Service for the
# workers and users. Build the image from the repository's Dockerfile and push it where
# the cluster pulls from; change `image` accordingly.
apiVersion: v1
kind: Service
metadata:
  name: raftsweep-server
  labels: {app: raftsweep, component: server}
spec:
  selector: {app: raftsweep, component: server}
  ports:
    - name: http
      port: 8080
      targetPort: http
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: raftsweep-server
  labels: {app: raftsweep, component: server}
spec:
  serviceName: raftsweep-server
  # One replica: a second server on the same database would be a second writer.
  replicas: 1
  selector:
    matchLabels: {app: raftsweep, component: server}
  template:
    metadata:
      labels: {app: raftsweep, component: server}
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8080"
        prometheus.io/path: /metrics
    spec:
      securityContext: {runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      initContainers:
        - name: tokens
          image: raftsweep:latest
          command:
            - sh
            - -c
            - >-
              raftsweep-server token import --db /data/raftsweep.db --role submit
              --name k8s-submit --from-file /secrets/submit_token &&
              raftsweep-server token import --db /data/raftsweep.db --role worker
              --name k8s-workers --from-file /secrets/worker_token &&
              raftsweep-server token import --db /data/raftsweep.db --role read
              --name k8s-metrics --from-file /secrets/read_token
          volumeMounts:
            - {name: data, mountPath: /data}
            - {name: tokens, mountPath: /secrets, readOnly: true}
      containers:
        - name: server
          image: raftsweep:latest
          command:
            - raftsweep-server
            - --db
            - /data/raftsweep.db
            - --listen
            - 0.0.0.0:8080
            - --local-workers
            - "0"
          ports:
            - {name: http, containerPort: 8080}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            failureThreshold: 6
          resources:
            requests: {cpu: 500m, memory: 512Mi}
            limits: {memory: 2Gi}
          volumeMounts:
            - {name: data, mountPath: /data}
      # The server finishes the requests in flight and closes the database on SIGTERM.
      terminationGracePeriodSeconds: 30
      volumes:
        - name: tokens
          secret:
            secretName: raftsweep-tokens
            defaultMode: 0400
  volumeClaimTemplates:
    - metadata:
        name: data
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 20Gi}
