apiVersion: apps/v1
kind: Deployment
metadata:
  name: ingest
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
  template:
    metadata:
      labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
    spec:
      # the image's unprivileged user; files on the volumes belong to its group
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: ingest
          image: bikvil/ingest:0.1.0
          imagePullPolicy: IfNotPresent
          securityContext:
            readOnlyRootFilesystem: true
            allowPrivilegeEscalation: false
            capabilities: {drop: [ALL]}
          resources:
            requests: {cpu: 100m, memory: 256Mi}
            limits: {memory: 1Gi}
          args: ["python", "-m", "bikvil_ingest"]
          env:
            - {name: BIKVIL_SERVICE, value: ingest}
            - {name: BIKVIL_ZENOH_MODE, value: client}
            # the router of this node (Service with internalTrafficPolicy Local, see router.yaml)
            - {name: BIKVIL_ZENOH_CONNECT, value: "tls/bikvil-router.bikvil.svc.cluster.local:7447"}
            # TLS with mutual authentication as ingest (Secret bikvil-certs-ingest, deploy/k8s/secrets.sh)
            - {name: BIKVIL_TLS_DIR, value: /certs}
            - {name: BIKVIL_DATA_DIR, value: /data}
            - {name: BIKVIL_LOG_LEVEL, value: INFO}
            - {name: BIKVIL_INGEST_PORT, value: "8080"}
            # the HTTP API's bearer token (Secret bikvil-ingest-token, key token; deploy/k8s/secrets.sh); without it
            # ingest generates one into its volume and logs it once
            - name: BIKVIL_INGEST_TOKEN
              valueFrom: {secretKeyRef: {name: bikvil-ingest-token, key: token, optional: true}}
          ports:
            - {name: http, containerPort: 8080, protocol: TCP}
          readinessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 8
          livenessProbe:
            exec: {command: ["python", "/opt/bikvil/healthcheck.py"]}
            initialDelaySeconds: 60
            periodSeconds: 30
            timeoutSeconds: 8
            failureThreshold: 4
          volumeMounts:
            - {name: certs, mountPath: /certs, readOnly: true}
            - {name: tmp, mountPath: /tmp}
            - {name: data, mountPath: /data}
      volumes:
        - name: certs
          secret: {secretName: bikvil-certs-ingest, defaultMode: 0440}
        - name: tmp
          emptyDir: {medium: Memory, sizeLimit: 256Mi}
        - name: data
          persistentVolumeClaim: {claimName: demos}
---
apiVersion: v1
kind: Service
metadata:
  name: ingest
  namespace: bikvil
  labels: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
spec:
  # cluster-internal: reach it with `kubectl -n bikvil port-forward svc/ingest 8080`, or put an Ingress with TLS
  # in front (the NetworkPolicy lets any client reach 8080; every endpoint but /healthz needs the token)
  type: ClusterIP
  selector: {app.kubernetes.io/part-of: bikvil, app.kubernetes.io/component: ingest}
  ports:
    - {name: http, port: 8080, targetPort: 8080, protocol: TCP}
